"""The NPFunction as a CasADi function, built from the trained weights.

The solver sees `J(pose, scene_bias)`: pose `(x, y, theta)` in the window frame and the per-step
scene bias (the embedding part of the first layer, computed once per control step by the
encoders), so CasADi differentiates the network exactly and code generation works.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from npfield_wb.potential.head import HeadWeights


def npfunction_casadi(
    weights: HeadWeights, scale: float = 1.0, name: str = "npfunction"
) -> ca.Function:
    """`J = f(pose (3,), bias (H1,))` as an SX-based `casadi.Function` (potential units).

    Args:
        weights: the head's weights (`head.head_weights(model)`).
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
