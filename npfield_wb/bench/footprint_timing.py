"""Timing of footprint computation for new arm configurations."""

from __future__ import annotations

import time

import numpy as np

from npfield_wb.footprint.arm_poses import sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot


def bench_footprint(
    robot: WholeBodyRobot,
    samples: int = 500,
    seed: int = 0,
    resolution: float = 0.10,
    size: int = 50,
    progress=None,
) -> dict:
    """Time polygon + image for arm configurations the robot has not seen before.

    Each configuration is a fresh random valid one, so no cache is hit but the base outline's
    (which every footprint reuses by design).

    Args:
        robot: the whole-body model.
        samples: number of configurations timed.
        seed: seed of the configurations.
        resolution: metres per image cell.
        size: image cells per side.
        progress: optional callable advanced by one per configuration (a progress bar).

    Returns:
        Figures in milliseconds: `footprint_ms_median`, `footprint_ms_p95`, `footprint_ms_mean`,
        and the settings used.
    """
    qs = sample_arm_configurations(robot, samples, seed)
    robot.footprint(qs[0]).image(resolution, size)  # warm the base outline's cache
    times = np.empty(samples)
    for k, q in enumerate(qs):
        start = time.perf_counter()
        footprint = robot.footprint(q)
        _ = footprint.polygon
        footprint.image(resolution, size)
        times[k] = (time.perf_counter() - start) * 1e3
        if progress is not None:
            progress(1)
    return {
        "benchmark": "footprint",
        "samples": samples,
        "resolution_m": resolution,
        "size": size,
        "footprint_ms_median": float(np.median(times)),
        "footprint_ms_p95": float(np.percentile(times, 95)),
        "footprint_ms_mean": float(times.mean()),
    }
