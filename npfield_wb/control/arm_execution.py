"""The arm as the controller runs it: its schedule and the one the planner is told, the
configuration it has, the arm motion under way (stowing, unstowing), and a moving arm's clock.

A scheduled change is made only where the new arm keeps the safety filter's clearance at the
pose the robot has then; until then the arm holds. A moving arm (an arm trajectory) goes along
its trajectory by the time since the last tick, no further than the global path was planned
for (`until`), where the motion keeps the filter's clearance (checked continuously); else it
holds, and its clock waits. With stowing, the arm moves only by the plan's arm motions.
"""

from __future__ import annotations

import numpy as np

from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.control.loop_config import LoopConfig
from npfield_wb.footprint.joint_reach import joint_reaches
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.mpc.safety_filter import SafetyFilter
from npfield_wb.planning.arm_motion import ArmMotion, ArmMotionConfig, ArmMotionPlanner
from npfield_wb.potential.whole_body_distance import WholeBodyDistance


class ArmExecution:
    """One run's arm (see the module's docstring).

    Attributes:
        schedule: the arm's schedule; `planned` the one the planner and the potential are told.
        q: `(6,)` radians, the configuration the arm has now.
        moving: the arm motion under way and the time it began, or None.
        holds: ticks a scheduled change (or a moving arm) was held.
        until: how far along its trajectory the global path lets a moving arm go, seconds.
    """

    def __init__(self, robot: WholeBodyRobot, config: LoopConfig, horizon: int, dt: float):
        self.robot, self.config, self.horizon, self.dt = robot, config, horizon, dt
        self.stowing = config.global_path.stow is not None
        self.schedule: ArmSchedule | None = None
        self.planned: ArmSchedule | None = None
        self.q: np.ndarray | None = None
        self.moving: tuple[ArmMotion, float] | None = None
        self.holds = 0
        self.until = np.inf
        self.clock = 0.0  # a moving arm's time along its trajectory
        self._read_at = 0.0  # the tick its clock was last read
        self.held = False
        self._checker: ArmMotionPlanner | None = None
        self._reach = joint_reaches(robot)[0]

    def set(self, schedule: ArmSchedule, planned: ArmSchedule, t: float, obstacles, kept_m):
        """Take `schedule` (and `planned`, told to the planner) at time `t`; a moving arm's
        motions are checked against `obstacles` (`WholeBodyDistance.obstacles`) to keep
        `kept_m`."""
        self.schedule, self.planned = schedule, planned
        self.q = schedule.at(t).copy()
        self.clock, self._read_at, self.held = t, t, False
        if schedule.moving:
            self._checker = ArmMotionPlanner(
                self.robot, obstacles, ArmMotionConfig(margin_m=kept_m)
            )

    def map_changed(self, obstacles) -> None:
        """Check a moving arm's motions against the new map's `obstacles`."""
        if self._checker is not None:
            self._checker = ArmMotionPlanner(self.robot, obstacles, self._checker.config)

    def at(self, t: float) -> np.ndarray:
        """`(6,)` the configuration at time `t`: along an arm motion under way, the
        interpolated one; else the arm's."""
        if self.moving is not None:
            motion, since = self.moving
            return motion.at(t - since)
        return self.q.copy()

    def end_motion(self) -> None:
        """The motion under way is over: the arm has its end."""
        motion, _ = self.moving
        self.q, self.moving = motion.end.copy(), None

    def follow(self, pose, t: float, exact: WholeBodyDistance, safety: SafetyFilter | None, kept_m):
        """The arm follows its schedule at `t` with the robot at `pose (3,)` (see the module's
        docstring)."""
        schedule = self.schedule
        if schedule.moving:
            self._advance(pose, t, safety, kept_m)
        elif not self.stowing and safety is not None:
            wanted = schedule.at(t)
            if not np.array_equal(wanted, self.q):
                clearance = exact.distance(pose[None], wanted).distance[0]
                if clearance >= safety.config.clearance_m:
                    self.q = wanted.copy()
                else:
                    self.holds += 1
        elif not self.stowing:
            self.q = schedule.at(t).copy()

    def _advance(self, pose, t: float, safety: SafetyFilter | None, kept_m: float) -> None:
        due = min(self.clock + max(t - self._read_at, 0.0), self.until)
        self._read_at = t
        wanted = self.schedule.at(due)
        if np.array_equal(wanted, self.q):
            self.clock, self.held = due, False
            return
        if safety is None or self._clear(pose, self.q, wanted, safety, kept_m):
            self.q, self.clock, self.held = wanted.copy(), due, False
        else:
            self.holds += 1
            self.held = True

    def _clear(self, pose, q_from, q_to, safety: SafetyFilter, kept_m: float) -> bool:
        """Whether the arm's straight motion `q_from -> q_to` keeps `kept_m` at `pose`: at once
        where the grid bound at `q_from`, less how far the motion can move an arm point,
        keeps it (and the checker's slack); else traced with Coal."""
        state = np.array([[pose[0], pose[1], 0.0, pose[2]]])
        reach = float(np.abs(q_to - q_from) @ self._reach)
        needed = kept_m + self._checker.config.map_slack_m
        if safety.lower_bound(state, q_from[None])[0] - reach >= needed:
            return True
        return self._checker.map_clear(pose, q_from, q_to)

    def stage_arms(self, t: float) -> np.ndarray:
        """`(N, 6)`: the arm configuration of each stage of the horizon from `t`."""
        n, dt = self.horizon, self.dt
        if self.stowing:
            return np.repeat(self.q[None], n, axis=0)
        if self.schedule.moving:
            if self.held or not self.config.preview_arm:
                return np.repeat(self.q[None], n, axis=0)
            # The arm's clock, not the run's: a held arm resumes where it stopped.
            times = np.minimum(np.round(self.clock + dt * np.arange(n), 9), self.until)
            return np.stack([self.schedule.at(s) for s in times])
        times = np.round(t + dt * np.arange(n), 9) if self.config.preview_arm else np.full(n, t)
        stage_arm = np.stack([self.planned.at(s) for s in times])
        if not np.array_equal(self.q, self.schedule.at(t)) or not np.array_equal(
            self.q, self.planned.at(t)
        ):
            # A held change: the robot drives on with the arm it has, to where the new one
            # fits (previewing the new arm there would hold it where it stands). An arm that
            # changed without the planner being told: the arm the robot has.
            stage_arm[:] = self.q
        return stage_arm

    def motion_m(self, stage_arm: np.ndarray) -> np.ndarray:
        """`(N,)` metres an arm point may move during each step of the horizon of
        `stage_arm (N, 6)` (0 where the arm does not move: `mpc.safety_filter`, 5.)."""
        n = len(stage_arm)
        if not self.schedule.moving or self.held:
            return np.zeros(n)
        last = self.schedule.at(min(self.clock + n * self.dt, self.until))
        ends = np.vstack([stage_arm[1:], last])
        return np.abs(ends - stage_arm) @ self._reach
