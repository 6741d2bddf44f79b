"""Build cost of the grid provider's pose tables and splines, at the map's resolution and finer.

The grid MPC pays this once per map and arm pose; the 2 cm resolution ablation pays it 25
times over, which is what this measures.
"""

from __future__ import annotations

import resource
import statistics
import sys
import time

from npfield_wb.errors import InputError
from npfield_wb.footprint.arm_poses import preset
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.generate import MapGeneratorConfig, generate_map
from npfield_wb.mpc.grid_provider import GridProviderConfig, table_spline

ARMS = ("folded", "outstretched", "side")


def _peak_resident_mb() -> float | None:
    """The process's peak resident memory so far, MB (Linux; None elsewhere)."""
    if not sys.platform.startswith("linux"):
        return None
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024  # kB on Linux


def bench_tables(
    robot: WholeBodyRobot,
    resolutions: tuple[float, ...] = (0.10, 0.02),
    size_m: float = 14.0,
    seed: int = 0,
    headings: int = 48,
    progress=None,
) -> dict:
    """Time the pose table and its B-spline for the preset arm poses on a generated city map.

    Args:
        robot: the whole-body model.
        resolutions: metres per table cell, each dividing the map's 0.1 m cells evenly; best
            given coarse to fine, since the memory figure is a running peak.
        size_m: side of the square map, metres (the benchmark problems' maps are 14 m).
        seed: map seed.
        headings: table headings over the full turn.
        progress: optional callable advanced by one per (resolution, arm).

    Returns:
        `rows`: per resolution and arm, `cells` (table values), `table_s` and `spline_s`;
        `by_resolution`: their medians per resolution and `peak_mb`, the process's peak
        resident memory once that resolution's tables were built (None off Linux).
    """
    if not resolutions:
        raise InputError("give at least one table resolution")
    grid = generate_map(seed, MapGeneratorConfig(kind="city", size_m=(size_m, size_m)))
    configs = [GridProviderConfig(headings=headings, resolution=r) for r in resolutions]
    for config in configs:
        config.table_grid(grid)  # every resolution is checked before any is timed
    rows, by_resolution = [], {}
    for resolution, config in zip(resolutions, configs, strict=True):
        mine = []
        for arm in ARMS:
            start = time.perf_counter()
            table = config.table(grid, robot.footprint(preset(arm)))
            built = time.perf_counter()
            table_spline(table)
            done = time.perf_counter()
            mine.append(
                {
                    "resolution_m": resolution,
                    "arm": arm,
                    "cells": int(table.potential.size),
                    "table_s": built - start,
                    "spline_s": done - built,
                }
            )
            del table
            if progress is not None:
                progress(1)
        rows.extend(mine)
        by_resolution[str(resolution)] = {
            **{
                key: statistics.median(r[key] for r in mine)
                for key in ("cells", "table_s", "spline_s")
            },
            "peak_mb": _peak_resident_mb(),
        }
    return {
        "benchmark": "tables",
        "map_m": size_m,
        "headings": headings,
        "rows": rows,
        "by_resolution": by_resolution,
    }
