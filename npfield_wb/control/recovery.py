"""The controller's progress checker and recoveries, as Nav2 has them.

The progress checker calls a robot stalled that has neither moved `progress_m` nor turned
`progress_rad` within `progress_window_s` of simulated time (Nav2's `SimpleProgressChecker`).
Each stall starts a recovery, at most `max_recoveries` in a run; they alternate as Nav2's
default behaviour tree's do: plan the global path again from where the robot stands; on the
next stall, back up `backup_m` straight (where the exact distance keeps the clearance along it)
and plan again once there; and so on. With a safety filter, each recovery also clears the
potential for `clear_potential_s` (Nav2's clear-costmap recovery).
"""

from __future__ import annotations

import math

import numpy as np

from npfield_wb.control.loop_config import LoopConfig
from npfield_wb.mpc.timed_path import TimedPath, TimedPathConfig
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.se2 import wrap_angle


class ProgressChecker:
    """Whether the robot makes progress (see the module's docstring)."""

    def __init__(self, config: LoopConfig):
        self.config = config
        self._since: tuple[np.ndarray, float] | None = None

    def reset(self, pose: np.ndarray, t: float) -> None:
        """Progress is measured from `pose (3,)` at time `t` on."""
        self._since = (np.array(pose, dtype=float), float(t))

    def stalled(self, pose: np.ndarray, t: float) -> bool:
        """Whether the robot at `pose (3,)` at `t` has made no progress for the window; a
        progress starts the window again (a stall does not: `reset` does)."""
        c = self.config
        since, at = self._since
        moved = np.hypot(*(pose[:2] - since[:2]))
        turned = abs(float(wrap_angle(pose[2] - since[2])))
        if moved >= c.progress_m or turned >= c.progress_rad:
            self.reset(pose, t)
            return False
        return t - at >= c.progress_window_s


class Recoveries:
    """The recoveries of one run (see the module's docstring): how many were made, the back-up
    under way and the time until which the potential is cleared."""

    def __init__(self, config: LoopConfig):
        self.config = config
        self.count = 0
        self.backups = 0
        self.backing_up: np.ndarray | None = None  # the pose a back-up under way ends at
        self.cleared_until = -math.inf  # the potential is off until then

    @property
    def exhausted(self) -> bool:
        return self.count >= self.config.max_recoveries

    def begin(self, t: float, clear_potential: bool) -> bool:
        """Count a recovery at `t`, clearing the potential where `clear_potential`; whether it
        is a back-up's turn (every second recovery)."""
        self.count += 1
        if clear_potential:
            self.cleared_until = t + self.config.clear_potential_s
        return self.count % 2 == 0

    def back_up(self, pose: np.ndarray, q: np.ndarray, exact: WholeBodyDistance, kept_m: float):
        """The path straight back by `backup_m` from `pose (3,)` with the arm `q (6,)` where the
        exact distance keeps `kept_m` along it (then the back-up is under way), else None."""
        c = self.config
        steps = max(2, math.ceil(c.backup_m / 0.02) + 1)
        back = np.linspace(0.0, c.backup_m, steps)[:, None]
        poses = np.column_stack(
            [pose[:2] - back * [math.cos(pose[2]), math.sin(pose[2])], np.full(steps, pose[2])]
        )
        if exact.distance(poses[1:], q).distance.min() < kept_m:
            return None
        directions = np.r_[0, np.full(steps - 1, -1)]
        path = TimedPath(poses, directions, TimedPathConfig(speed=min(c.speed, 0.3)))
        self.backups += 1
        self.backing_up = path.poses[-1]
        return path

    def backed_up(self, pose: np.ndarray) -> bool:
        """Whether a back-up under way ends at `pose (3,)` (within 5 cm): then it is done."""
        if self.backing_up is None or np.hypot(*(pose[:2] - self.backing_up[:2])) > 0.05:
            return False
        self.backing_up = None
        return True
