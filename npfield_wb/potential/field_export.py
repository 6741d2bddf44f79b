"""The learned field as portable files: a CasADi function, generated C, ONNX models, and a
JSON file that says how to feed them.

What a user's own controller needs per control step: the map window and the footprint image
(`(S, S)`, 1 = occupied) go through the encoders once, giving the scene bias; the head then
gives the potential `J` and its gradient for any pose in the window's frame, inside the
solver. Written to `out`:

- `npfield_head.casadi`: `npfield_head(pose (3,), bias (H1,)) -> (J, dJ/dpose (3,))`, in
  potential units, loadable with `casadi.Function.load` in any CasADi or acados project;
- `npfield_head.c`, `npfield_head.h`: the same function as C (CasADi's code generator), with
  `example.c`, a program that evaluates it for the pose and bias on its command line, and
  `build.sh` that compiles it with `cc`;
- `map_encoder.onnx` (`map (B, 1, S, S) -> m (B, M)`), `footprint_encoder.onnx`
  (`footprint (B, 1, S, S) -> f (B, F)`), `scene_bias.onnx` (`m, f -> bias (B, H1)`) and
  `head.onnx` (`pose (B, 3), bias (B, H1) -> J (B,), dJ/dpose (B, 3)`, potential units),
  all float32;
- `field.json`: the window (cells, metres per cell, where it is placed), J_o's settings,
  the input and output layout, and the file names.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import casadi as ca

from npfield_wb.errors import NPFieldError
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.npfunction_casadi import npfunction_casadi, npfunction_gradient_casadi

HEAD = "npfield_head"
ONNX_FILES = ("map_encoder.onnx", "footprint_encoder.onnx", "scene_bias.onnx", "head.onnx")

_EXAMPLE_C = """/* Evaluate the NPField head: ./example x y theta b_1 ... b_{H1}
 * (pose in the window frame: metres from the window's centre, radians; the scene bias from
 * the encoders). Prints J and dJ/dx, dJ/dy, dJ/dtheta. */
#include <stdio.h>
#include <stdlib.h>
#include "npfield_head.h"

int main(int argc, char **argv) {
  casadi_int n_arg, n_res, n_iw, n_w;
  casadi_real pose[3], bias[%(bias)d], value[1], grad[3];
  if (argc != 4 + %(bias)d) {
    fprintf(stderr, "usage: %%s x y theta and %(bias)d bias values\\n", argv[0]);
    return 2;
  }
  for (int k = 0; k < 3; ++k) pose[k] = atof(argv[1 + k]);
  for (int k = 0; k < %(bias)d; ++k) bias[k] = atof(argv[4 + k]);
  %(name)s_work(&n_arg, &n_res, &n_iw, &n_w);
  const casadi_real **arg = malloc(n_arg * sizeof(*arg));
  casadi_real **res = malloc(n_res * sizeof(*res));
  casadi_int *iw = malloc((n_iw + 1) * sizeof(*iw));
  casadi_real *w = malloc((n_w + 1) * sizeof(*w));
  arg[0] = pose;
  arg[1] = bias;
  res[0] = value;
  res[1] = grad;
  if (%(name)s(arg, res, iw, w, 0)) return 1;
  printf("%%.17g %%.17g %%.17g %%.17g\\n", value[0], grad[0], grad[1], grad[2]);
  free(arg);
  free(res);
  free(iw);
  free(w);
  return 0;
}
"""

_BUILD_SH = """#!/bin/sh
# Build the example that evaluates the exported NPField head.
set -e
cd "$(dirname "$0")"
${CC:-cc} -O2 -o example example.c npfield_head.c -lm
"""


def head_function(npfield: NPField) -> ca.Function:
    """`npfield_head(pose, bias) -> (J, dJ)` in potential units."""
    return npfunction_gradient_casadi(npfunction_casadi(npfield.weights, npfield.scale, HEAD))


def export_field(npfield: NPField, out: str | Path, onnx: bool = True) -> dict[str, str]:
    """Write the files of the module docstring to `out`; returns them by role.

    Raises:
        NPFieldError: `onnx` and the `onnx` package is not installed (the message names the
            extra).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    function = head_function(npfield)
    name = function.name()
    files = {"casadi": out / f"{HEAD}.casadi"}
    function.save(str(files["casadi"]))
    generator = ca.CodeGenerator(f"{HEAD}.c", {"with_header": True})
    generator.add(function)
    generator.generate(str(out) + "/")
    files["c"], files["header"] = out / f"{HEAD}.c", out / f"{HEAD}.h"
    bias = function.size1_in(1)
    files["example"] = out / "example.c"
    files["example"].write_text(_EXAMPLE_C % {"bias": bias, "name": name})
    files["build"] = out / "build.sh"
    files["build"].write_text(_BUILD_SH)
    files["build"].chmod(0o755)
    if onnx:
        files.update(export_onnx(npfield, out))
    files["json"] = out / "field.json"
    files["json"].write_text(json.dumps(_description(npfield, function, files), indent=2) + "\n")
    return {role: str(path) for role, path in files.items()}


def _description(npfield: NPField, function: ca.Function, files: dict[str, Path]) -> dict:
    c = npfield.config
    return {
        "model": str(npfield.path),
        "window": {
            "cells": c.image_size,
            "resolution_m": c.resolution,
            "side_m": c.image_size * c.resolution,
            "placement": dataclasses.asdict(npfield.placement),
            "placement_note": (
                "the window is centred lookahead_m ahead of the base, snapped to cell corners, "
                "and moved once the wanted centre is 0.5 m away; images are (S, S) float, "
                "row 0 at the window's lowest y, 1 = occupied"
            ),
        },
        "potential": dataclasses.asdict(npfield.potential_config),
        "scale": npfield.scale,
        "inputs": {
            "pose": "(3,) x, y metres from the window's centre, theta radians (world heading)",
            "bias": f"({function.size1_in(1)},) the scene bias from the encoders",
            "map": f"(1, 1, {c.image_size}, {c.image_size}) float32 window occupancy",
            "footprint": f"(1, 1, {c.image_size}, {c.image_size}) float32 footprint image",
        },
        "outputs": {
            "J": "the potential, units of J_o (w1 pi at contact)",
            "dJ": "(3,) dJ/d(x, y, theta)",
        },
        "embeddings": {"map": c.map_embedding, "footprint": c.footprint_embedding},
        "casadi_function": function.name(),
        "files": {role: path.name for role, path in files.items() if role != "json"},
    }


def export_onnx(npfield: NPField, out: str | Path) -> dict[str, Path]:
    """The four ONNX models of the module docstring in `out`; returns their paths by role."""
    out = Path(out)
    try:
        import onnx  # noqa: F401
    except ImportError:
        raise NPFieldError(
            "ONNX export needs the onnx package: pip install 'npfield-wb[export]' "
            "(or export with --no-onnx)"
        ) from None
    import torch

    model = npfield.model.eval()
    s = npfield.image_size
    m_dim, f_dim = model.config.map_embedding, model.config.footprint_embedding
    bias_dim = npfield.weights.first_pose_w.shape[0]
    scale = float(npfield.scale)

    class SceneBias(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.npfunction = model.npfunction

        def forward(self, m, f):
            return self.npfunction.scene_bias(torch.cat([m, f], dim=1))

    class Head(torch.nn.Module):
        """J and dJ/dpose, the gradient carried forward through the layers (as `head.py`
        does in numpy), since ONNX has no autograd."""

        def __init__(self):
            super().__init__()
            self.f = model.npfunction

        def forward(self, pose, bias):
            f, half = self.f, self.f.half_extent
            x, y, th = pose[:, 0], pose[:, 1], pose[:, 2]
            h = torch.stack([x / half, y / half, torch.sin(th), torch.cos(th)], dim=1)
            zero, one = torch.zeros_like(x), torch.ones_like(x) / half
            tangents = torch.stack(
                [
                    torch.stack([one, zero, zero, zero], dim=1),
                    torch.stack([zero, one, zero, zero], dim=1),
                    torch.stack([zero, zero, torch.cos(th), -torch.sin(th)], dim=1),
                ]
            )  # (3, B, 4): d features / d (x, y, theta)
            layers = [(f.pose.weight, f.pose.bias), (f.first_pose.weight, bias)]
            layers += [(layer.weight, layer.bias) for layer in f.hidden]
            for w, b in layers:
                h = torch.tanh(h @ w.T + b)
                tangents = (1.0 - h**2)[None] * (tangents @ w.T)
            value = (h @ f.out.weight[0] + f.out.bias[0]) * scale
            gradient = (tangents @ f.out.weight[0]).T * scale
            return value, gradient

    image = torch.zeros(1, 1, s, s)
    batch = {0: "batch"}
    jobs = (
        ("map_encoder.onnx", model.map_encoder, (image,), ["map"], ["m"]),
        ("footprint_encoder.onnx", model.footprint_encoder, (image,), ["footprint"], ["f"]),
        (
            "scene_bias.onnx",
            SceneBias(),
            (torch.zeros(1, m_dim), torch.zeros(1, f_dim)),
            ["m", "f"],
            ["bias"],
        ),
        (
            "head.onnx",
            Head(),
            (torch.zeros(1, 3), torch.zeros(1, bias_dim)),
            ["pose", "bias"],
            ["J", "dJ"],
        ),
    )
    files = {}
    # The attention stage's fused fast path has no ONNX form; the plain one is the same maths.
    fast = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        _export_jobs(torch, jobs, out, batch, files)
    finally:
        torch.backends.mha.set_fastpath_enabled(fast)
    return files


def _export_jobs(torch, jobs, out: Path, batch: dict, files: dict) -> None:
    import warnings

    with torch.no_grad(), warnings.catch_warnings():
        # The tracer warns of shapes it records as constants; the batch axes are declared.
        warnings.simplefilter("ignore", torch.jit.TracerWarning)
        for file, module, example, inputs, outputs in jobs:
            path = out / file
            torch.onnx.export(
                module,
                example,
                str(path),
                input_names=inputs,
                output_names=outputs,
                dynamic_axes={k: batch for k in (*inputs, *outputs)},
                dynamo=False,
            )
            files[file.removesuffix(".onnx")] = path
