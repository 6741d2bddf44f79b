"""`npfield-wb footprint`: the robot's footprint for an arm configuration."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npfield_wb.cli.common import add_json, config_option, emit, floats, option_value, seed
from npfield_wb.errors import NPFieldError
from npfield_wb.potential.config import PotentialConfig

NAME = "footprint"
HELP = "footprint of the robot for an arm configuration"


def add(sub) -> None:
    p = sub.add_parser(NAME, help=HELP)
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--pose", default="folded", help="folded | outstretched | side | random (default folded)"
    )
    group.add_argument("--q", help="six joint angles in radians, 'q1,...,q6' (write --q=-1,...)")
    p.add_argument("--seed", type=seed, default=0, help="seed for --pose random")
    config_option(p, PotentialConfig, "resolution", text="metres per image cell")
    config_option(p, PotentialConfig, "window_size", "--size", text="image cells per side")
    p.add_argument("--max-height", type=float, default=None, help="ignore geometry above (m)")
    p.add_argument("--png", type=Path, help="write a picture of the footprint")
    p.add_argument(
        "--nav2",
        action="store_true",
        help="print the outline in Nav2's footprint parameter syntax ([[x, y], ...], metres)",
    )
    p.add_argument("--padding", type=float, default=0.0, help="--nav2: grow the outline (m)")
    p.add_argument("--vertices", type=int, help="--nav2: at most this many (a covering hull)")
    p.add_argument(
        "--concave", action="store_true", help="--nav2: the union of the pieces, not its hull"
    )
    add_json(p)
    p.set_defaults(run=run)


def arm_configuration(robot, q_text: str | None, pose: str, seed: int = 0):
    """`(q (6,), name)` from `--q` or a pose name (a preset or `random`), validated."""
    from npfield_wb.footprint import ARM_PRESETS, preset, sample_arm_configurations

    if q_text is not None:
        return robot.require_valid(floats(q_text, "--q")), "custom"
    if pose == "random":
        return sample_arm_configurations(robot, 1, seed)[0], "random"
    if pose in ARM_PRESETS:
        return preset(pose), pose
    known = ", ".join([*sorted(ARM_PRESETS), "random"])
    raise NPFieldError(f"unknown arm pose '{pose}' (known: {known})")


def run(args) -> None:
    from npfield_wb.footprint import WholeBodyRobot

    resolution = option_value(args, PotentialConfig, "resolution")
    size = option_value(args, PotentialConfig, "window_size")
    if resolution <= 0 or size <= 0:
        raise NPFieldError("--resolution and --size must be positive")
    robot = WholeBodyRobot()
    q, pose = arm_configuration(robot, args.q, args.pose, args.seed)
    footprint = robot.footprint(q, max_height=args.max_height)
    image = footprint.image(resolution, size)
    result = {
        "pose": pose,
        "q": q.tolist(),
        "area_m2": footprint.area_m2,
        "bbox_m": footprint.bbox.tolist(),
        "reach_beyond_chassis_m": footprint.reach_beyond_chassis,
        "max_height_m": args.max_height,
        "resolution_m": resolution,
        "size": size,
        "polygon": footprint.rings(),
        "cells": np.argwhere(image).tolist(),
    }
    nav2_only = args.padding != 0.0 or args.vertices is not None or args.concave
    if nav2_only and not args.nav2:
        raise NPFieldError("--padding, --vertices and --concave go with --nav2")
    if args.png:
        from npfield_wb.viz.figures import plot_footprint

        result["png"] = str(plot_footprint(footprint, args.png, resolution, size))
    if args.nav2:
        from npfield_wb.ros.footprint_polygon import footprint_points, nav2_footprint

        points = footprint_points(robot, q, args.padding, args.vertices, not args.concave)
        result["nav2_footprint"] = nav2_footprint(points)
        emit(result, args.json, result["nav2_footprint"])
        return
    bbox = ", ".join(f"{v:.3f}" for v in footprint.bbox)
    emit(
        result,
        args.json,
        f"{pose}: area {footprint.area_m2:.3f} m2, bbox [{bbox}] m, {int(image.sum())} cells",
    )
