"""Timing of the encoders and of the exported NPFunction (the parts of one control step)."""

from __future__ import annotations

import time

import numpy as np

from npfield_wb.footprint.arm_poses import preset
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.generate import generate_map
from npfield_wb.potential.export import npfunction_casadi, npfunction_gradient_casadi
from npfield_wb.potential.npfield import NPField


def _median_us(fn, repeats: int) -> float:
    times = np.empty(repeats)
    for k in range(repeats):
        start = time.perf_counter()
        fn()
        times[k] = time.perf_counter() - start
    return float(np.median(times) * 1e6)


def bench_model(npfield: NPField, repeats: int = 200) -> dict:
    """Median timings: one map window + one footprint encoded (ms); one NPFunction call through
    CasADi, without and with its gradient (microseconds); and the numpy head for 30 poses."""
    robot = WholeBodyRobot()
    grid = generate_map(0)
    window = npfield.window(grid, (10.0, 10.0, 0.0)).blocked
    footprint = robot.footprint(preset("outstretched")).image(
        npfield.resolution, npfield.image_size
    )
    for _ in range(5):
        npfield.encode(window[None], footprint[None])
    encode_us = _median_us(lambda: npfield.encode(window[None], footprint[None]), repeats)
    bias = npfield.encode(window[None], footprint[None])[0]
    function = npfunction_casadi(npfield.weights, npfield.scale)
    with_grad = npfunction_gradient_casadi(function)
    pose = np.array([0.3, -0.2, 0.4])
    value_us = _median_us(lambda: function(pose, bias), repeats * 5)
    grad_us = _median_us(lambda: with_grad(pose, bias), repeats * 5)
    poses = np.random.default_rng(0).uniform(-2, 2, (30, 3))
    horizon_us = _median_us(lambda: npfield.potential_local(poses, bias), repeats)
    return {
        "benchmark": "model",
        "model": str(npfield.path),
        "encode_ms": encode_us / 1e3,
        "npfunction_us": value_us,
        "npfunction_grad_us": grad_us,
        "numpy_head_30_poses_us": horizon_us,
    }
