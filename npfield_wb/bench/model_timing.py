"""Timing of the encoders and of the exported NPFunction (the parts of one control step)."""

from __future__ import annotations

import tempfile
import time

import numpy as np

from npfield_wb.codegen import compile_function
from npfield_wb.errors import NPFieldError
from npfield_wb.footprint.arm_poses import preset
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.generate import generate_map
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.npfunction_casadi import npfunction_casadi, npfunction_gradient_casadi


def _median_us(fn, repeats: int) -> float:
    times = np.empty(repeats)
    for k in range(repeats):
        start = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - start
    return float(np.median(times) * 1e6)


def bench_model(npfield: NPField, repeats: int = 200, compiled: bool = True) -> dict:
    """Median timings: one map window + one footprint encoded (ms); one NPFunction evaluation in
    CasADi, without and with its gradient (microseconds, from a mapped call over 1000 poses), a
    single call from Python, and the numpy head (value and gradient) for 30 poses."""
    robot = WholeBodyRobot()
    grid = generate_map(0)
    window = npfield.window(grid, (10.0, 10.0, 0.0)).blocked
    footprint = npfield.footprint_image(robot.footprint(preset("outstretched")))
    for _ in range(5):
        npfield.encode(window[None], footprint[None])
    encode_us = _median_us(lambda: npfield.encode(window[None], footprint[None]), repeats)
    bias = npfield.encode(window[None], footprint[None])[0]
    function = npfunction_casadi(npfield.weights, npfield.scale)
    with_grad = npfunction_gradient_casadi(function)
    pose = np.array([0.3, -0.2, 0.4])
    # Inside a solver the function is called from compiled code; evaluating it over many poses
    # in one mapped call measures that cost without Python's per-call overhead.
    batch = 1000
    poses = np.random.default_rng(0).uniform(-2, 2, (batch, 3)).T
    biases = np.tile(bias[:, None], batch)
    value_map, grad_map = function.map(batch), with_grad.map(batch)
    value_us = _median_us(lambda: value_map(poses, biases), max(repeats // 10, 5)) / batch
    grad_us = _median_us(lambda: grad_map(poses, biases), max(repeats // 10, 5)) / batch
    call_us = _median_us(lambda: with_grad(pose, bias), repeats * 5)
    native_figures = {}
    targets = (("npfunction_compiled_us", value_map), ("npfunction_compiled_grad_us", grad_map))
    with tempfile.TemporaryDirectory() as folder:
        try:
            for key, fn in targets if compiled else ():
                native = compile_function(fn, folder)
                native(poses, biases)
                run = lambda native=native: native(poses, biases)  # noqa: E731
                native_figures[key] = _median_us(run, 20) / batch
        except NPFieldError as exc:
            native_figures["compiled"] = f"not measured: {exc}"
    horizon = poses[:, :30].T.copy()
    horizon_us = _median_us(lambda: npfield.potential_local(horizon, bias), repeats)
    onnx_figures = _onnx_timings(npfield, window, footprint, bias, horizon, repeats)
    stage_figures = _stage_footprint_timings(npfield, robot, grid, max(repeats // 20, 5))
    return {
        "benchmark": "model",
        "model": str(npfield.path),
        "encode_ms": encode_us / 1e3,
        "npfunction_us": value_us,
        "npfunction_grad_us": grad_us,
        "npfunction_grad_python_call_us": call_us,
        **native_figures,
        "numpy_head_30_poses_us": horizon_us,
        **onnx_figures,
        **stage_figures,
    }


def _stage_footprint_timings(npfield, robot, grid, repeats: int) -> dict:
    """Milliseconds (medians) for 30 distinct per-stage footprints, the arm sweeping from the
    folded to the outstretched pose over the horizon: their images; 30 separate encodes; one
    batched encode of the 30 (window, footprint) pairs; the map part once and the footprint
    part batched (what `NPFieldProvider.prepare` does at the start of a run); and a control
    step's parameters once they are prepared (a lookup per stage, the window's map part kept)."""
    from npfield_wb.mpc.npfield_provider import NPFieldProvider

    folded, out = preset("folded"), preset("outstretched")
    window = npfield.window(grid, (10.0, 10.0, 0.0)).blocked

    def configurations(k):
        # New configurations every repeat: footprints are kept per configuration.
        return folded + np.linspace(0.0, 1.0, 30)[:, None] * (out - folded) + 1e-7 * k

    def images(k):
        return np.stack([npfield.footprint_image(robot.footprint(q)) for q in configurations(k)])

    counter = iter(range(1, 10**9))
    images_ms = _median_us(lambda: images(next(counter)), repeats) / 1e3
    shapes = images(0)
    windows = np.repeat(window[None], 30, axis=0)
    separate_ms = (
        _median_us(lambda: [npfield.encode(window[None], f[None]) for f in shapes], repeats) / 1e3
    )
    batched_ms = _median_us(lambda: npfield.encode(windows, shapes), repeats) / 1e3
    split_ms = (
        _median_us(lambda: npfield.map_bias(window[None]) + npfield.footprint_bias(shapes), repeats)
        / 1e3
    )
    provider = NPFieldProvider(npfield, robot)
    arm = configurations(0)
    provider.prepare(arm)
    pose = np.array([10.0, 10.0, 0.0])
    provider.step_parameters(grid, pose, arm)
    lookup_ms = _median_us(lambda: provider.step_parameters(grid, pose, arm), repeats * 10) / 1e3
    return {
        "stage_footprint_images_30_ms": images_ms,
        "stage_encode_30_separate_ms": separate_ms,
        "stage_encode_30_batched_ms": batched_ms,
        "stage_encode_30_map_once_ms": split_ms,
        "stage_parameters_30_prepared_ms": lookup_ms,
    }


def _onnx_timings(npfield, window, footprint, bias, horizon, repeats) -> dict:
    """ONNX Runtime (CPU): encoders and scene bias for one window (ms), and the head with its
    gradient for 30 poses (microseconds); not measured without onnxruntime."""
    try:
        import onnxruntime
    except ImportError:
        return {"onnx": "not measured: onnxruntime is not installed (npfield-wb[export])"}
    from npfield_wb.potential.field_export import export_onnx

    with tempfile.TemporaryDirectory() as folder:
        files = export_onnx(npfield, folder)
        options = onnxruntime.SessionOptions()
        session = {
            role: onnxruntime.InferenceSession(
                str(path), options, providers=["CPUExecutionProvider"]
            )
            for role, path in files.items()
        }
    image = {"map": window[None, None].astype(np.float32)}
    shape = {"footprint": footprint[None, None].astype(np.float32)}

    def encode():
        (m,) = session["map_encoder"].run(None, image)
        (f,) = session["footprint_encoder"].run(None, shape)
        return session["scene_bias"].run(None, {"m": m, "f": f})[0]

    head_in = {
        "pose": horizon.astype(np.float32),
        "bias": np.tile(bias.astype(np.float32), (len(horizon), 1)),
    }
    for _ in range(5):
        encode()
    return {
        "onnx_encode_ms": _median_us(encode, repeats) / 1e3,
        "onnx_head_30_poses_us": _median_us(lambda: session["head"].run(None, head_in), repeats),
    }
