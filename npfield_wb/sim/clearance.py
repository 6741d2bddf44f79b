"""Exact clearance of a run: the whole body, and each part of the robot, at every step."""

from __future__ import annotations

import numpy as np

from npfield_wb.footprint.configurations import group_by_configuration
from npfield_wb.footprint.joint_reach import joint_reaches
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.dynamics import motion_between, step_fractions
from npfield_wb.potential.grid_distance import GridDistance, footprint_samples
from npfield_wb.potential.whole_body_distance import (
    ObstacleBoxes,
    WholeBodyDistance,
    WholeBodyDistanceResult,
)

BASE_PART = "base"


def whole_body_clearance(
    robot: WholeBodyRobot, grid: OccupancyGrid, states: np.ndarray, arm: np.ndarray
) -> WholeBodyDistanceResult:
    """Exact whole-body signed distance and its witness points at each step.

    Args:
        states: `(T, 4)` `x, y, v, theta`.
        arm: `(T, 6)` the arm configuration at each step.
    """
    return WholeBodyDistance(robot, grid).along(np.asarray(states)[:, [0, 1, 3]], arm)


def motion_clearance(
    robot: WholeBodyRobot,
    grid: OccupancyGrid,
    states: np.ndarray,
    controls: np.ndarray,
    arm: np.ndarray,
    vehicle,
    dt: float,
    step_m: float = 0.02,
    step_rad: float = 0.02,
    exact_within_m: float = 0.5,
    per_step: bool = False,
    arm_moves: bool = False,
) -> np.ndarray:
    """Whole-body clearance of the motion a run drove, between its steps included.

    Step `k` goes from `states[k]` under `controls[k]` with the arm `arm[k]`; it is sampled
    every `step_m` / `step_rad` (`mpc.dynamics.motion_between`), so a state between two steps
    whose arms differ is measured with both. With `arm_moves` (an arm trajectory), the arm
    moves during step `k` from `arm[k]` to `arm[k + 1]` in a straight joint-space line at a
    steady rate, and the samples also cover that motion (each arm point moves at most
    `sum_j r_j |dq_j|` in a step, `r` the joints' reaches: `footprint.joint_reach.joint_reaches`),
    each measured with the arm it has then. Samples whose grid lower bound
    (`GridDistance.lower_bound`, with a moving arm that of the step's first arm less how far
    the arm has moved since) is below `exact_within_m` get the exact distance; the others
    keep the bound, so the least value, and every value below `exact_within_m`, is exact.

    Args:
        states: `(T, 4)` the run's states; `controls (T, 2)` and `arm (T, 6)` at each (the
            last control is not driven).

    Returns:
        `(M,)` metres, one per sample; `per_step`: `(T,)`, the least along each step (the
        last entry: the last state).
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    arm = np.atleast_2d(np.asarray(arm, dtype=float))
    moved = np.zeros(max(len(states) - 1, 0))
    if arm_moves and len(states) > 1:
        moved = np.abs(np.diff(arm, axis=0)) @ joint_reaches(robot)[0]
    sampled, step = motion_between(
        vehicle, states, controls[: len(states) - 1], dt, step_m, step_rad, moved
    )
    sampled = np.vstack([sampled, states[-1:]])
    step_arm = np.vstack([arm[step], arm[-1:]])  # the arm each step starts with
    shift = np.zeros(len(sampled))
    sampled_arm = step_arm
    if arm_moves and len(states) > 1:
        fraction = step_fractions(step)
        shift[:-1] = fraction * moved[step]
        sampled_arm = np.vstack(
            [arm[step] + fraction[:, None] * (arm[step + 1] - arm[step]), arm[-1:]]
        )
    poses = sampled[:, [0, 1, 3]]
    out = np.empty(len(poses))
    bound = GridDistance(grid)
    for q, rows in group_by_configuration(step_arm):
        points = footprint_samples(robot.footprint(q), grid.resolution)
        out[rows] = bound.lower_bound(points, poses[rows]) - shift[rows]
    near = np.flatnonzero(out < exact_within_m)
    if len(near):
        out[near] = WholeBodyDistance(robot, grid).along(poses[near], sampled_arm[near]).distance
    if not per_step:
        return out
    least = np.full(len(states), np.inf)
    np.minimum.at(least, np.r_[step, len(states) - 1], out)
    return least


def robot_parts(robot: WholeBodyRobot) -> dict[str, np.ndarray]:
    """Piece indices of each part: `base` (everything not on the arm) and each arm link."""
    parts = {BASE_PART: [i for i, p in enumerate(robot.pieces) if not p.is_arm]}
    for i, piece in enumerate(robot.pieces):
        if piece.is_arm:
            parts.setdefault(piece.link, []).append(i)
    return {name: np.array(indices) for name, indices in parts.items()}


def clearance_by_part(
    robot: WholeBodyRobot, grid: OccupancyGrid, states: np.ndarray, arm: np.ndarray
) -> dict[str, np.ndarray]:
    """Exact signed distance `(T,)` metres of each robot part (see `robot_parts`) per step."""
    boxes = ObstacleBoxes(grid)
    poses = np.asarray(states)[:, [0, 1, 3]]
    return {
        name: WholeBodyDistance(robot, boxes, pieces=indices).along(poses, arm).distance
        for name, indices in robot_parts(robot).items()
    }


def clearance_report(
    robot: WholeBodyRobot, grid: OccupancyGrid, trajectory: dict[str, np.ndarray]
) -> dict:
    """Per-part clearance of a run read with `read_trajectory`: `t`, `parts` (name -> list,
    metres per step), `min_m` and `closest_part` (the part that came closest, and when)."""
    states = np.column_stack(
        [trajectory["x"], trajectory["y"], trajectory["v"], trajectory["theta"]]
    )
    arm = np.column_stack([trajectory[f"q{k}"] for k in range(1, 7)])
    parts = clearance_by_part(robot, grid, states, arm)
    minima = {name: float(d.min()) for name, d in parts.items()}
    closest = min(minima, key=minima.get)
    return {
        "t": trajectory["t"].tolist(),
        "parts": {name: d.tolist() for name, d in parts.items()},
        "min_m": minima,
        "closest_part": closest,
        "closest_t": float(trajectory["t"][int(np.argmin(parts[closest]))]),
    }
