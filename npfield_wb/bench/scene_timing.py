"""How long the Meshcat scene of a large map takes to build."""

from __future__ import annotations

import time

import numpy as np

from npfield_wb.footprint.arm_poses import preset
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.generate import MapGeneratorConfig, generate_map
from npfield_wb.maps.rectangles import merge_rectangles
from npfield_wb.viz.meshcat_scene import RobotScene
from npfield_wb.viz.run_view import start_visualizer, stop_visualizer


def bench_scene(robot: WholeBodyRobot, size_m: float = 50.0, seed: int = 0) -> dict:
    """Seconds to build the scene (map, robot, footprint, clearance) of a generated city map
    of `size_m` x `size_m` metres on a running Meshcat server, and to pose the robot once."""
    grid = generate_map(seed, MapGeneratorConfig(kind="city", size_m=(size_m, size_m)))
    vis = start_visualizer()
    try:
        start = time.perf_counter()
        scene = RobotScene(vis, robot, grid, origin=(size_m / 2, size_m / 2))
        scene.show(scene.root, (size_m / 2, size_m / 2, 0.3), preset("outstretched"))
        build_s = time.perf_counter() - start
        start = time.perf_counter()
        scene.show(scene.root, (size_m / 2 + 1, size_m / 2, 0.5), preset("side"))
        pose_s = time.perf_counter() - start
    finally:
        stop_visualizer(vis)
    return {
        "map_m": size_m,
        "cells": int(np.prod(grid.shape)),
        "obstacle_boxes": len(merge_rectangles(grid.blocked)),
        "scene_build_s": build_s,
        "pose_update_s": pose_s,
    }
