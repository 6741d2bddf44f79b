"""The NPFunction as a CasADi function, built from the trained weights.

The solver sees `J(pose, scene_bias)`: pose `(x, y, theta)` in the window frame and the per-step
scene bias (the embedding part of the first layer, computed once per control step by the
encoders), so CasADi differentiates the network exactly and code generation works.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
from pathlib import Path

import casadi as ca
import numpy as np

from npfield_wb.errors import NPFieldError
from npfield_wb.potential.npfield import HeadWeights


def npfunction_casadi(
    weights: HeadWeights, scale: float = 1.0, name: str = "npfunction"
) -> ca.Function:
    """`J = f(pose (3,), bias (H1,))` as an SX-based `casadi.Function` (potential units).

    Args:
        weights: the head's weights (`npfield.head_weights(model)`).
        scale: potential units per network output (`w1 * pi`).
        name: function name (and C symbol under code generation).
    """
    pose = ca.SX.sym("pose", 3)
    bias = ca.SX.sym("bias", weights.first_pose_w.shape[0])
    L = weights.half_extent
    feat = ca.vertcat(pose[0] / L, pose[1] / L, ca.sin(pose[2]), ca.cos(pose[2]))
    h = ca.tanh(ca.mtimes(ca.DM(weights.pose_w), feat) + ca.DM(weights.pose_b))
    h = ca.tanh(ca.mtimes(ca.DM(weights.first_pose_w), h) + bias)
    for w, b in weights.hidden:
        h = ca.tanh(ca.mtimes(ca.DM(w), h) + ca.DM(b))
    value = scale * (ca.mtimes(ca.DM(weights.out_w), h) + ca.DM(weights.out_b))
    return ca.Function(name, [pose, bias], [value], ["pose", "bias"], ["J"])


def npfunction_gradient_casadi(function: ca.Function) -> ca.Function:
    """`(J, dJ/dpose)` of a function made by :func:`npfunction_casadi`."""
    pose = ca.SX.sym("pose", 3)
    bias = ca.SX.sym("bias", function.size1_in(1))
    value = function(pose, bias)
    return ca.Function(
        function.name() + "_grad",
        [pose, bias],
        [value, ca.gradient(value, pose)],
        ["pose", "bias"],
        ["J", "dJ"],
    )


def evaluate(function: ca.Function, poses: np.ndarray, bias: np.ndarray) -> np.ndarray:
    """Evaluate over `(N, 3)` poses with one bias `(H1,)`; returns `(N,)`."""
    mapped = function.map(len(poses))
    return np.asarray(
        mapped(np.asarray(poses, dtype=float).T, np.tile(bias[:, None], len(poses)))
    ).ravel()


def compile_function(function: ca.Function, folder: str | Path, flags=("-O3",)) -> ca.Function:
    """C code generation and compilation of a CasADi function, cached on disk.

    The shared library is named after a hash of the function (weights included), so a changed
    function is rebuilt and an unchanged one is loaded again without compiling.

    Args:
        function: the function (it and a name-prefixed copy are generated).
        folder: cache folder.
        flags: compiler flags.

    Returns:
        The compiled function, loaded with `casadi.external`.

    Raises:
        NPFieldError: no C compiler on this machine, or compilation failed.
    """
    compiler = shutil.which("cc") or shutil.which("gcc")
    if compiler is None:
        raise NPFieldError("no C compiler (cc or gcc) found for code generation")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    digest = hashlib.sha256((function.serialize() + " ".join(flags)).encode()).hexdigest()[:16]
    stem = f"{function.name()}_{digest}"
    library = folder / f"{stem}.so"
    if not library.exists():
        generator = ca.CodeGenerator(f"{stem}.c")
        generator.add(function)
        generator.generate(str(folder) + "/")
        tmp = folder / f"{stem}.so.tmp{os.getpid()}"
        result = subprocess.run(
            [compiler, *flags, "-shared", "-fPIC", str(folder / f"{stem}.c"), "-o", str(tmp)],
            capture_output=True,
            text=True,
        )
        if result.returncode != 0:
            raise NPFieldError(f"compiling {stem}.c failed: {result.stderr.strip()[:200]}")
        os.replace(tmp, library)
    return ca.external(function.name(), str(library))
