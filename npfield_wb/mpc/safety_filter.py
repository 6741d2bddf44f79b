"""A safety filter: the plan's next states checked with the exact whole-body distance.

The obstacle potential is a cost: the solver may pay it, and a learned potential may miss a
contact altogether (a thin arm link over a small block). Before a plan is sent, the states the
robot could no longer avoid (those within its braking distance) are placed with the arm they
will have and measured against the map by Coal, the same exact signed distance that judges a
run; a plan that comes too close is replaced by braking. Far from obstacles the grid signed
distance (the labels' fast method) already proves the states clear and Coal is not called.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.configurations import PerConfiguration, group_by_configuration
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.grid_distance import GridDistance, footprint_samples
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance
from npfield_wb.se2 import poses_between


@dataclass(frozen=True)
class SafetyFilterConfig:
    """Settings of the safety filter.

    Attributes:
        clearance_m: a plan whose states within braking distance come closer to an obstacle
            than this (exact whole-body signed distance, metres) is not sent.
        tolerance_m: a robot already closer than `clearance_m` (a tight doorway, an arm
            that swung near a wall) may still move while it gets no closer than this below
            its own distance, so it can leave.
        step_m: the motion between planned states is checked at poses this far apart at most.
        step_rad: and this far apart in heading at most.
    """

    clearance_m: float = 0.05
    tolerance_m: float = 0.005
    step_m: float = 0.02
    step_rad: float = 0.02

    def __post_init__(self):
        for name in ("clearance_m", "tolerance_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"safety filter setting {name} must be >= 0, got {value}")


class SafetyFilter:
    """Exact whole-body clearance of planned states on one map.

    Args:
        robot: the robot.
        grid: the map.
        config: filter settings.
    """

    def __init__(
        self, robot: WholeBodyRobot, grid: OccupancyGrid, config: SafetyFilterConfig | None = None
    ):
        self.robot = robot
        self.grid = grid
        self.config = config or SafetyFilterConfig()
        self._exact = WholeBodyDistance(robot, ObstacleBoxes(grid))
        self._grid = GridDistance(grid)
        self._samples = PerConfiguration(
            lambda q: footprint_samples(robot.footprint(q), grid.resolution)
        )
        # The grid distance of the footprint's sample points exceeds the exact one by at most
        # the distance of a point to its cell's centre plus the outline's half spacing, below
        # one cell (docs/benchmarks.md, "The MPC", gives the largest excess measured).
        self._slack = grid.resolution

    def clearance(self, states: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """`(K,)` metres: exact signed distance of `states (K, 4)` (x, y, v, theta) with the
        arm of each `(K, 6)`."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        return self._exact.along(states[:, [0, 1, 3]], arm).distance

    def lower_bound(self, states: np.ndarray, arm: np.ndarray) -> np.ndarray:
        """`(K,)` metres that the exact clearance of `states (K, 4)` with `arm (K, 6)` is not
        below: the grid distance of the footprint's sample points less a cell."""
        states = np.atleast_2d(np.asarray(states, dtype=float))
        out = np.empty(len(states))
        for q, rows in group_by_configuration(arm):
            out[rows] = self._grid.label_points(self._samples(q), states[rows][:, [0, 1, 3]])[0]
        return out - self._slack

    def blocks(self, states: np.ndarray, arm: np.ndarray) -> bool:
        """Whether the plan's `states (K, 4)` (the first is where the robot stands), with the
        arm of each `(K, 6)`, come closer than allowed.

        The motion between consecutive states is checked too, at poses at most `step_m` and
        `step_rad` apart (each with the arm of both states it lies between).
        """
        states, arm = densify_states(states, arm, self.config.step_m, self.config.step_rad)
        c = self.config
        bound = self.lower_bound(states[1:], arm[1:])
        near = np.flatnonzero(bound < c.clearance_m) + 1
        if len(near) == 0:
            return False
        # Coal only where the grid bound does not already clear the state.
        d = self.clearance(states[np.r_[0, near]], arm[np.r_[0, near]])
        return bool(d[1:].min() < min(c.clearance_m, d[0] - c.tolerance_m))


def densify_states(
    states: np.ndarray, arm: np.ndarray, step_m: float, step_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """States `(K, 4)` with poses in between, so that along the motion no two neighbouring
    poses are more than `step_m` / `step_rad` apart, and the arm `(K, 6)` of each.

    The first state stays first, then the poses in order of the motion, each with the arm of
    the state it leads to. A pose between two states whose arms differ appears once more, at
    the end, with the earlier arm. Speeds are interpolated like the poses.
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    arm = np.atleast_2d(np.asarray(arm, dtype=float))
    if len(states) < 2:
        return states, arm
    poses, segment, fraction = poses_between(states[:, [0, 1, 3]], step_m, step_rad)
    speed = states[segment, 2] + fraction * (states[segment + 1, 2] - states[segment, 2])
    inside = np.column_stack([poses[:, :2], speed, poses[:, 2]])
    changed = np.any(arm[segment] != arm[segment + 1], axis=1)
    return (
        np.vstack([states[:1], inside, inside[changed]]),
        np.vstack([arm[:1], arm[segment + 1], arm[segment[changed]]]),
    )
