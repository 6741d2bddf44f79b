"""The embeddable controller: call `Controller.step` once per tick with the robot's pose and
speed, and send the `Command` it returns to the base (and its arm configuration to the arm).

It owns what a navigation stack around a local planner owns: the global path (SE(2) or
Theta*) and its legs between arm motions, the reference along it, the potential's per-stage
parameters, the MPC and its safety filter, the progress checker and Nav2-style recoveries
(replan, back up), replanning when the map changes, arm schedules (held where the new arm does
not fit) and the arm motions of a plan that stows the arm. `sim.closed_loop.run_closed_loop`
is a simulator around it: every benchmark drives this code.

    controller = Controller(grid, robot, provider)
    controller.set_arm(ArmSchedule.constant(preset("folded")))
    controller.set_goal(goal, start)
    while True:
        command = controller.step(pose, v, t)     # pose (x, y, theta), v m/s, t seconds
        if command.status in ("reached", "stalled"):
            break
        base.send(command.v, command.omega)       # cmd_vel; command.arm: the arm's target
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from npfield_wb.control.arm_schedule import ArmSchedule, validate_schedule
from npfield_wb.control.command import Command
from npfield_wb.control.loop_config import LoopConfig
from npfield_wb.errors import InputError, NoPathError
from npfield_wb.footprint.joint_reach import joint_reaches
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.providers import PotentialProvider
from npfield_wb.mpc.reference import PolylineReference
from npfield_wb.mpc.safety_filter import SafetyFilter
from npfield_wb.mpc.solver import MPC, MPCConfig
from npfield_wb.mpc.timed_path import TimedPath, TimedPathConfig, TimedPathReference
from npfield_wb.planning.arm_modes import Reconfiguration
from npfield_wb.planning.arm_motion import ArmMotion, ArmMotionConfig, ArmMotionPlanner
from npfield_wb.planning.global_path import plan_global_path
from npfield_wb.planning.path_metrics import path_length
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.planning.swept_arm import SWEPT_STEP_M, swept_configurations
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.se2 import as_poses, wrap_angle

MAX_CHECKED_CONFIGURATIONS = 8  # beyond this many, a path is checked with their swept footprint


class Controller:
    """The controller of one robot on one map (which may change: `update_map`).

    Args:
        grid: the map (or a local costmap), as an `OccupancyGrid` (`ros.occupancy_grid`
            converts a `nav_msgs/OccupancyGrid`).
        robot: the robot.
        provider: the obstacle potential (`mpc.provider_factory.make_provider`).
        mpc_config: MPC settings.
        config: the controller's settings (`LoopConfig`).
    """

    def __init__(
        self,
        grid: OccupancyGrid,
        robot: WholeBodyRobot,
        provider: PotentialProvider,
        mpc_config: MPCConfig | None = None,
        config: LoopConfig | None = None,
    ):
        self.grid = grid
        self.robot = robot
        self.provider = provider
        self.mpc_config = mpc_config or MPCConfig()
        self.config = config or LoopConfig()
        # The SE(2) search's boxes, tables and relaxed problems, kept between replans on the
        # same map (a map update drops them).
        self.search_tables = SearchTables()
        self.stow = self.config.global_path.stow
        # The SE(2) search ends its path within the loop's goal tolerance, where that is the
        # tighter, so that a run that follows the path arrives.
        search = self.config.global_path.hybrid_astar
        self.global_path = replace(
            self.config.global_path,
            hybrid_astar=replace(
                search,
                goal_tolerance_m=min(search.goal_tolerance_m, self.config.goal_tolerance_m),
                goal_tolerance_rad=min(search.goal_tolerance_rad, self.config.goal_tolerance_rad),
            ),
        )
        self.exact = WholeBodyDistance(robot, grid)
        self.mpc = MPC(provider, self.mpc_config)
        c = self.config
        self.safety = (
            None if c.safety_filter is None else SafetyFilter(robot, grid, c.safety_filter)
        )
        self.arm_planner = (
            None
            if self.stow is None
            else ArmMotionPlanner(robot, self.exact.obstacles, self.stow.motion)
        )
        provider.reset()
        self.schedule: ArmSchedule | None = None
        self.planned: ArmSchedule | None = None
        self.arm_q: np.ndarray | None = None  # the arm's configuration now
        self.goal: np.ndarray | None = None
        self.path = np.empty((0, 2))  # the global path's points
        self.legs: list[_Leg] = []
        self.follower = None
        self.se2 = False  # whether the current global path is the SE(2) planner's
        self.travel_s = 0.0  # the current global path's travel time at the reference speed
        self._path_check = None  # its poses and arms, to see whether a map change blocks it
        self.global_time_s = 0.0
        self.replans = self.recoveries = self.backups = self.arm_holds = 0
        self.failures = self.brakes = self.tracking_plans = 0
        self.distinct_stage_arms = 0  # the most distinct arms one step's stages had
        self.reconfigurations: list[dict] = []
        self.map_updates: list[dict] = []
        self._planned_at = 0.0
        self._backing_up = None  # the pose a back-up in progress ends at
        self._cleared_until = -math.inf  # the potential is off until then (a recovery)
        self._progress: tuple[np.ndarray, float] | None = None
        self._moving: tuple[ArmMotion, float] | None = None  # arm motion under way, since when
        self._hold_lead = False
        self._t = 0.0
        self._reach = joint_reaches(robot)[0]
        self._arm_t = self._arm_clock = 0.0  # a moving arm's clock, and the tick it was read
        self._arm_held = False
        self._arm_checker: ArmMotionPlanner | None = None
        self._arm_until = np.inf  # how far along its trajectory the path lets the arm go
        self._window_tried_at = -np.inf
        self._window_wait_s = 1.0  # sim seconds before the next try at a longer window

    @property
    def kept_m(self) -> float:
        """Metres of exact clearance the controller keeps: the safety filter's, or 0."""
        c = self.config.safety_filter
        return 0.0 if c is None else c.clearance_m

    def arm_at(self, t: float) -> np.ndarray:
        """`(6,)` the arm's configuration at time `t`: along an arm motion under way, the
        interpolated one; else the arm the robot has."""
        if self._moving is not None:
            motion, since = self._moving
            return motion.at(t - since)
        return self.arm_q.copy()

    # --- inputs -----------------------------------------------------------------------------

    def set_arm(self, schedule, planned: ArmSchedule | None = None) -> None:
        """The arm: a configuration `(6,)` or an `ArmSchedule` (times from the run's start),
        and optionally the schedule the planner and the potential are told (default the
        same; a different one shows what the footprint is worth, or that an arm changed
        unannounced). Each configuration is validated.

        Raises:
            InputError: a configuration in self-collision or under the ground margin, or an
                arm schedule with stowing (which carries one configuration).
        """
        if not isinstance(schedule, ArmSchedule):
            schedule = ArmSchedule.constant(np.asarray(schedule, dtype=float))
        if self.stow is not None and (len(schedule.times) > 1 or planned is not None):
            raise InputError(
                "stowing the arm needs one carried arm configuration, not an arm schedule"
            )
        planned = planned or schedule
        if schedule.moving and planned is not schedule:
            raise InputError("an arm trajectory is told to the planner as it is driven")
        validate_schedule(self.robot, schedule)
        if planned is not schedule:
            validate_schedule(self.robot, planned)
        self.schedule, self.planned = schedule, planned
        self.arm_q = schedule.at(self._t).copy()
        self._arm_t, self._arm_clock, self._arm_held = self._t, self._t, False
        if schedule.moving:
            self._arm_checker = ArmMotionPlanner(
                self.robot, self.exact.obstacles, ArmMotionConfig(margin_m=self.kept_m)
            )
            # The configurations of every stage the run may have, on the control step's grid.
            span = schedule.duration_s + self.mpc_config.horizon * self.mpc_config.dt
            stages = schedule.sampled(self.mpc_config.dt, span)
            self.provider.prepare(stages)
            if self.safety is not None:
                self.safety.prepare(stages)

    def set_goal(self, goal, start) -> None:
        """Plan the global path from `start (x, y, theta)` to `goal (x, y, theta)`.

        Raises:
            InputError: no arm set yet.
            NoPathError: no global path between them for the footprints (its `planning_s`
                the time spent looking, also counted in `global_time_s`).
        """
        if self.schedule is None:
            raise InputError("set the arm (set_arm) before the goal")
        self.goal = np.asarray(goal, dtype=float)
        start = np.asarray(start, dtype=float)
        began = time.perf_counter()
        try:
            self.path, self.legs, self.travel_s = self._plan_from(start)
        except NoPathError as error:
            error.planning_s = time.perf_counter() - began
            raise
        finally:
            self.global_time_s += time.perf_counter() - began
        self.follower = self.legs[0].follower
        self._planned_at = self._t
        self._progress = (start.copy(), self._t)
        self._cleared_until = -math.inf
        self.mpc.reset()

    def update_map(self, grid: OccupancyGrid, pose, t: float) -> dict:
        """Take a changed map (same shape, resolution and origin) at time `t` while the robot
        is at `pose (3,)`: the provider rebuilds what it keeps of the map, the safety filter and
        the exact checks use the new one, and the global path is planned again when the
        rest of it no longer keeps the filter's clearance, or where cells were freed (a
        shorter way may have opened). Returns the record kept in `map_updates`."""
        old = self.grid
        if (grid.shape, grid.resolution, grid.origin) != (old.shape, old.resolution, old.origin):
            raise InputError(
                f"a map update must keep the map's {old.shape} cells at {old.resolution} m "
                f"from origin {old.origin}, got {grid.shape} at {grid.resolution} m from "
                f"{grid.origin}"
            )
        freed = bool(np.any(old.blocked & ~grid.blocked))
        pose = as_poses(np.reshape(pose, (1, -1)), "the pose")[0]
        self._t = float(t)
        self.grid = grid
        self.exact = WholeBodyDistance(self.robot, grid)
        if self.safety is not None:
            self.safety = SafetyFilter(self.robot, grid, self.config.safety_filter)
        if self.arm_planner is not None:
            self.arm_planner = ArmMotionPlanner(self.robot, self.exact.obstacles, self.stow.motion)
        if self._arm_checker is not None:
            self._arm_checker = ArmMotionPlanner(
                self.robot, self.exact.obstacles, self._arm_checker.config
            )
        # The solver evaluates the potential through the provider, so it keeps its warm start.
        self.provider.update_map(grid)
        blocked = False
        if self._path_check is not None:
            poses, path_arms = self._path_check
            ahead = int(np.argmin(np.linalg.norm(poses[:, :2] - pose[:2], axis=1)))
            if path_arms is None:  # many configurations: their swept footprint
                least = self.exact.swept(poses[ahead:], self._path_told).min()
            else:
                least = min(
                    self.exact.along(poses[ahead:], a[ahead:]).distance.min() for a in path_arms
                )
            blocked = bool(least < self.kept_m)
        found = self._replan(pose) if self.goal is not None and (blocked or freed) else False
        update = {"time_s": self._t, "blocked": blocked, "replanned": found}
        self.map_updates.append(update)
        return update

    # --- the tick ---------------------------------------------------------------------------

    def step(self, pose, v: float, t: float, fault: str | None = None) -> Command:
        """One tick at time `t` (seconds) with the robot at `pose (x, y, theta)` moving at
        `v` m/s. `fault` injects a solver failure for soak tests (`MPC.solve`)."""
        started, planned_before = time.perf_counter(), self.global_time_s
        pose = as_poses(np.reshape(pose, (1, -1)), "the pose")[0]
        if not (math.isfinite(v) and math.isfinite(t)):
            raise InputError(f"the speed v and the time t must be finite, got {v} and {t}")
        self._t = float(t)
        seen = np.array([pose[0], pose[1], float(v), pose[2]])
        c, mpc_config = self.config, self.mpc_config
        dt, n = mpc_config.dt, mpc_config.horizon
        if self.goal is None or not self.legs:
            return self._still(seen, "no_path")
        if self._moving is not None:
            motion, since = self._moving
            if t - since < motion.duration_s - 1e-9:
                return self._holding(seen, motion.at(t - since))
            self.arm_q, self._moving = motion.end.copy(), None
            self.legs.pop(0)
            self.follower = self.legs[0].follower
            self.mpc.reset()
            self._progress = (pose.copy(), t)
        schedule = self.schedule
        if schedule.moving:
            self._advance_arm(pose, t)
        elif self.stow is None and self.safety is not None:
            # A scheduled arm change is made only where the new arm keeps the safety filter's
            # clearance at the pose the robot has then (the robot may stand off the plan);
            # until then the arm holds.
            wanted = schedule.at(t)
            if not np.array_equal(wanted, self.arm_q):
                if (
                    self.exact.distance(pose[None], wanted).distance[0]
                    >= self.safety.config.clearance_m
                ):
                    self.arm_q = wanted.copy()
                else:
                    self.arm_holds += 1
        elif self.stow is None:
            self.arm_q = schedule.at(t).copy()
        leg = self.legs[0]
        if leg.reconfiguration is None and self._arrived(seen, self.goal, self.se2):
            return self._still(seen, "reached")
        standing = abs(seen[2]) <= 0.05
        if (
            leg.reconfiguration is not None
            and standing
            and (
                self._arrived(seen, leg.end, True)
                or np.linalg.norm(seen[:2] - leg.end[:2]) <= c.reconfigure_within_m
            )
        ):
            motion = self.arm_planner.plan(pose, self.arm_q, leg.reconfiguration.motion.end)
            if motion is not None:
                self._moving = (motion, t)
                self.reconfigurations.append(
                    {
                        "time_s": t,
                        "pose": pose.tolist(),
                        "from": self.arm_q.tolist(),
                        "to": motion.end.tolist(),
                        "duration_s": motion.duration_s,
                        "min_clearance_m": float(
                            self.exact.moving(pose, motion.samples(0.02)).min()
                        ),
                    }
                )
                return self._holding(seen, motion.at(0.0))
            # No clear arm motion where the robot stands: a recovery, planned from here.
            if self.recoveries >= c.max_recoveries:
                return self._still(seen, "stalled")
            self.recoveries += 1
            self._replan(pose)
            self._progress = (pose.copy(), t)
        progress_pose, progress_t = self._progress
        moved = np.hypot(*(pose[:2] - progress_pose[:2]))
        turned = abs(float(wrap_angle(pose[2] - progress_pose[2])))
        if moved >= c.progress_m or turned >= c.progress_rad:
            self._progress = (pose.copy(), t)
        elif t - progress_t >= c.progress_window_s:
            if self.recoveries >= c.max_recoveries:
                return self._still(seen, "stalled")
            self.recoveries += 1
            self._progress = (pose.copy(), t)
            if self.safety is not None:
                self._cleared_until = t + c.clear_potential_s
            # As Nav2's recovery sequence: replan first; on the next stall, back up, then replan.
            backup = self._backup_path(pose, self.arm_q) if self.recoveries % 2 == 0 else None
            if backup is not None:
                self.backups += 1
                self.follower = TimedPathReference(backup, dt, n)
                self._backing_up = backup.poses[-1]
                self.mpc.reset()
            else:
                self._replan(pose)
        if self._backing_up is not None and np.hypot(*(pose[:2] - self._backing_up[:2])) <= 0.05:
            self._backing_up = None
            self._replan(pose)
        if (
            c.replan_period_s is not None
            and self._backing_up is None
            and t - self._planned_at >= c.replan_period_s - 1e-9
        ):
            self._replan(pose)
        elif (
            self.schedule.moving
            and self._backing_up is None
            and self._arm_t >= self._arm_until - n * dt
            and t - self._window_tried_at >= self._window_wait_s - 1e-9
        ):
            # The arm nears the end of what the path was planned for: the next window. Tries
            # that find none wait twice as long each time (up to 8 s), so a waiting arm does
            # not keep the planner busy.
            found = self._replan(pose, longer_window=True)
            self._window_wait_s = 1.0 if found else min(2 * self._window_wait_s, 8.0)
        stage_arm = self._stage_arm(t)
        distinct = len(np.unique(stage_arm, axis=0))
        self.distinct_stage_arms = max(self.distinct_stage_arms, distinct)
        params = self.provider.step_parameters(self.grid, pose, stage_arm)
        reference = self.follower.next(seen, self._hold_lead)
        relax = self._relax(seen, reference, t)
        check, check_step = None, (0.02, 0.02)
        if self.safety is not None:
            # The arm of stage k is the arm the robot has while it drives step k; a moving
            # arm's samples keep how far it moves in the step more.
            moved = self._arm_motion_m(stage_arm)
            check = lambda s, k, arm=stage_arm, f=self.safety, m=moved: f.blocks(  # noqa: E731
                s, arm[k], k, m[k]
            )
            check_step = (self.safety.config.step_m, self.safety.config.step_rad)
        plan = self.mpc.solve(seen, reference, params, relax, check, check_step, fault)
        self.failures += int(plan.fallback)
        self.brakes += int(plan.braked)
        self.tracking_plans += int(plan.tracking)
        self._hold_lead = plan.braked or bool(
            c.lead_hold_potential is not None
            and len(plan.potential)
            and plan.potential.max() > c.lead_hold_potential
        )
        status = "braking" if plan.braked else "fallback" if plan.fallback else "ok"
        control = plan.controls[0].copy()
        return Command(
            v=float(plan.states[1, 2]),
            omega=self._yaw_rate(seen, control),
            acceleration=float(control[0]),
            control=control,
            arm=self.arm_q.copy(),
            horizon=plan.states,
            status=status,
            plan=plan,
            encode_s=params.encode_s,
            step_s=time.perf_counter() - started - (self.global_time_s - planned_before),
        )

    # --- pieces of the tick -----------------------------------------------------------------

    def _advance_arm(self, pose: np.ndarray, t: float) -> None:
        """Move a moving arm along its trajectory by the time since the last tick, no further
        than the global path was planned for (`LoopConfig.arm_window_s`), where the motion
        keeps the safety filter's clearance at the pose the robot has (checked continuously,
        `ArmMotionPlanner.map_clear`); else it holds, and its clock waits."""
        due = min(self._arm_t + max(t - self._arm_clock, 0.0), self._arm_until)
        self._arm_clock = t
        wanted = self.schedule.at(due)
        if np.array_equal(wanted, self.arm_q):
            self._arm_t, self._arm_held = due, False
            return
        if self.safety is None or self._arm_clear(pose, self.arm_q, wanted):
            self.arm_q, self._arm_t, self._arm_held = wanted.copy(), due, False
        else:
            self.arm_holds += 1
            self._arm_held = True

    def _arm_clear(self, pose: np.ndarray, q_from: np.ndarray, q_to: np.ndarray) -> bool:
        """Whether the arm's straight motion `q_from -> q_to` keeps the safety filter's
        clearance at `pose`: at once where the grid bound at `q_from`, less how far the motion
        can move an arm point, keeps it (and the checker's slack); else traced with Coal."""
        state = np.array([[pose[0], pose[1], 0.0, pose[2]]])
        reach = float(np.abs(q_to - q_from) @ self._reach)
        needed = self.kept_m + self._arm_checker.config.map_slack_m
        if self.safety.lower_bound(state, q_from[None])[0] - reach >= needed:
            return True
        return self._arm_checker.map_clear(pose, q_from, q_to)

    def _arm_motion_m(self, stage_arm: np.ndarray) -> np.ndarray:
        """`(N,)` metres an arm point may move during each step of the horizon (0 where the
        arm does not move: `mpc.safety_filter`, 5.)."""
        n = len(stage_arm)
        if not self.schedule.moving or self._arm_held:
            return np.zeros(n)
        last = self.schedule.at(min(self._arm_t + n * self.mpc_config.dt, self._arm_until))
        ends = np.vstack([stage_arm[1:], last])
        return np.abs(ends - stage_arm) @ self._reach

    def _stage_arm(self, t: float) -> np.ndarray:
        """`(N, 6)`: the arm configuration of each stage of the horizon."""
        n, dt = self.mpc_config.horizon, self.mpc_config.dt
        if self.stow is not None:
            return np.repeat(self.arm_q[None], n, axis=0)
        if self.schedule.moving:
            if self._arm_held or not self.config.preview_arm:
                return np.repeat(self.arm_q[None], n, axis=0)
            # The arm's clock, not the run's: a held arm resumes where it stopped.
            times = np.minimum(np.round(self._arm_t + dt * np.arange(n), 9), self._arm_until)
            return np.stack([self.schedule.at(s) for s in times])
        times = np.round(t + dt * np.arange(n), 9) if self.config.preview_arm else np.full(n, t)
        stage_arm = np.stack([self.planned.at(s) for s in times])
        if not np.array_equal(self.arm_q, self.schedule.at(t)) or not np.array_equal(
            self.arm_q, self.planned.at(t)
        ):
            # A held change: the robot drives on with the arm it has, to where the new one
            # fits (previewing the new arm there would hold it where it stands). An arm that
            # changed without the planner being told: the arm the robot has.
            stage_arm[:] = self.arm_q
        return stage_arm

    def _relax(self, seen: np.ndarray, reference: np.ndarray, t: float) -> np.ndarray:
        """`(N,)` factors on the potential's weight of stages 1..N (see `LoopConfig`)."""
        c = self.config
        if t < self._cleared_until:
            return np.zeros(len(reference) - 1)
        # The leg's end: the goal, or the pose where the arm is to move.
        end = self.goal if self.legs[0].reconfiguration is None else self.legs[0].end
        to_goal = np.linalg.norm(reference[1:, :2] - end[:2], axis=1)
        relax = np.clip(to_goal / max(c.goal_relax_m, 1e-9), c.goal_relax_min, 1.0)
        if c.tight_clearance_m > 0 and isinstance(self.follower, TimedPathReference):
            room = np.clip(self.follower.clearance()[1:] / c.tight_clearance_m, 0.0, 1.0)
            relax = relax * (c.tight_weight + (1.0 - c.tight_weight) * room)
        if self.se2 and np.linalg.norm(seen[:2] - end[:2]) <= c.goal_tolerance_m:
            # Only the goal's heading is left: the plan's last rotation in place, which its
            # check and the safety filter keep clear; a potential that rises as the arm turns
            # (a learned one, wrong by centimetres) would hold the robot short of it.
            relax = np.zeros_like(relax)
        return relax

    def _arrived(self, seen: np.ndarray, at: np.ndarray, heading: bool) -> bool:
        c = self.config
        return bool(
            np.linalg.norm(seen[:2] - at[:2]) <= c.goal_tolerance_m
            and (not heading or abs(float(wrap_angle(seen[3] - at[2]))) <= c.goal_tolerance_rad)
        )

    def _braking_control(self, seen: np.ndarray) -> np.ndarray:
        a_max = self.mpc_config.a_max
        return np.array([float(np.clip(-seen[2] / self.mpc_config.dt, -a_max, a_max)), 0.0])

    def _holding(self, seen: np.ndarray, arm: np.ndarray) -> Command:
        """The base holds still (braking to a stop) while the arm moves to `arm`."""
        control = self._braking_control(seen)
        v = float(seen[2] + control[0] * self.mpc_config.dt)
        return Command(
            v, 0.0, float(control[0]), control, arm.copy(), np.empty((0, 4)), "reconfiguring"
        )

    def _still(self, seen: np.ndarray, status: str) -> Command:
        arm = self.arm_q.copy() if self.arm_q is not None else np.zeros(6)
        return Command(0.0, 0.0, 0.0, np.zeros(2), arm, np.empty((0, 4)), status)

    def _yaw_rate(self, seen: np.ndarray, control: np.ndarray) -> float:
        if self.mpc_config.model == "diff_drive":
            return float(control[1])
        return float(seen[2] * math.tan(control[1]) / self.mpc_config.wheelbase)

    def _plan_from(self, pose: np.ndarray, longer_window: bool = False):
        """The global path from `pose (3,)`, its legs and its travel time (`longer_window`:
        see `_windowed_path`)."""
        c, dt, n = self.config, self.mpc_config.dt, self.mpc_config.horizon
        # Sized for the footprints the planner is told of, like the potential, and for the
        # arm the robot has, should that be another (changed without the planner told). A
        # planner that stows is told the carried arm alone, and where the arm is now (it
        # may be stowed): its arm modes hold the rest.
        told = self.planned.configurations
        if self.schedule.moving:
            planned_path, told = self._windowed_path(pose, longer_window)
        else:
            if self.stow is None and not np.any(np.all(told == self.arm_q, axis=1)):
                told = np.vstack([told, self.arm_q])
            planned_path = plan_global_path(
                self.grid,
                self.robot,
                pose,
                self.goal,
                told,
                self.global_path,
                start_arm=self.arm_q if self.stow is not None else None,
                tables=self.search_tables,
            )
        self.se2 = planned_path.se2 is not None
        self._path_check = _path_poses(planned_path, told, self.arm_q)
        self._path_told = told
        if self.se2:
            return planned_path.points, *_se2_legs(
                planned_path.se2, self.exact, told, self.arm_q, c.speed, dt, n
            )
        points = planned_path.points
        follower = PolylineReference(points, c.speed, dt, n, c.lead_m)
        return points, [_Leg(follower, self.goal)], path_length(points) / c.speed

    def _windowed_path(self, pose: np.ndarray, longer_window: bool = False):
        """A moving arm's global path from `pose`, and the configurations it was planned for:
        those of the next `arm_window_s` of the trajectory, or of shorter windows where that
        finds none, down to the arm where it is (`LoopConfig.arm_window_s`). Sets how far
        along its trajectory the arm may go. `longer_window`: only windows that reach further
        than the arm may go now are tried.

        Raises:
            NoPathError: no window has a path."""
        c, schedule, tau = self.config, self.schedule, self._arm_t
        windows = (c.arm_window_s, c.arm_window_s / 4, 0.0)
        if longer_window:
            windows = tuple(w for w in windows if tau + w > self._arm_until + 1e-9)
            if not windows:
                raise NoPathError("no longer window of the arm trajectory to plan for")
        # A window whose sweep does not fit where the robot stands is not planned around by
        # Theta*: a shorter window is tried instead. A try for a longer window, with a path
        # in hand, gets a fifth of the search's budget.
        global_path = replace(self.global_path, theta_star_fallback=False)
        if longer_window:
            global_path = global_path.shortened(5)
        self._window_tried_at = self._t
        for k, window in enumerate(windows):
            until = tau + window
            rows = (schedule.times > tau) & (schedule.times < until)
            ends = [self.arm_q, *schedule.configurations[rows], schedule.at(until)]
            told = swept_configurations(self.robot, np.array(ends), SWEPT_STEP_M)
            try:
                path = plan_global_path(
                    self.grid,
                    self.robot,
                    pose,
                    self.goal,
                    told,
                    global_path,
                    swept_step_m=SWEPT_STEP_M,
                    tables=self.search_tables,
                )
            except NoPathError:
                if k == len(windows) - 1:
                    raise
                continue
            self._arm_until = np.inf if until >= schedule.duration_s else until
            return path, told
        raise NoPathError("no window of the arm trajectory to plan for")

    def _replan(self, pose: np.ndarray, longer_window: bool = False) -> bool:
        """Plan again from `pose`; whether a path was found (else the old one is kept).
        `longer_window`: only a path that lets a moving arm go further along its trajectory
        replaces the current one (a failed try is not counted as a replan)."""
        began = time.perf_counter()
        if not longer_window:
            self.replans += 1
            self._planned_at = self._t
        try:
            self.path, self.legs, self.travel_s = self._plan_from(pose, longer_window)
            self.follower = self.legs[0].follower
            self.mpc.reset()
            found = True
            if longer_window:
                self.replans += 1
                self._planned_at = self._t
        except NoPathError:
            found = False  # no path from here: keep the old one, the next stall counts too
        self.global_time_s += time.perf_counter() - began
        return found

    def _backup_path(self, pose: np.ndarray, q: np.ndarray) -> TimedPath | None:
        """Straight back by `backup_m` from `pose`, if the exact distance keeps the safety
        filter's clearance (or 0) all along it, every 2 cm."""
        c = self.config
        steps = max(2, math.ceil(c.backup_m / 0.02) + 1)
        back = np.linspace(0.0, c.backup_m, steps)[:, None]
        poses = np.column_stack(
            [pose[:2] - back * [math.cos(pose[2]), math.sin(pose[2])], np.full(steps, pose[2])]
        )
        if self.exact.distance(poses[1:], q).distance.min() < self.kept_m:
            return None
        directions = np.r_[0, np.full(steps - 1, -1)]
        return TimedPath(poses, directions, TimedPathConfig(speed=min(c.speed, 0.3)))


@dataclass(frozen=True)
class _Leg:
    """A part of the global path driven with one arm configuration: its follower, the pose it
    ends at, and the arm motion made there (None: the last leg, ending at the goal)."""

    follower: TimedPathReference | PolylineReference
    end: np.ndarray
    reconfiguration: Reconfiguration | None = None


def _path_poses(planned_path, configurations, arm_q) -> tuple[np.ndarray, np.ndarray]:
    """The global path's poses `(K, 3)` and arms `(C, K, 6)` to check them with (any of the
    `C` may block), to see whether a changed map blocks it: the SE(2) path's poses with the
    arm of their leg (or each planned configuration in turn), a Theta* path's points
    heading along their segments."""
    se2_path = planned_path.se2
    if se2_path is not None and se2_path.reconfigurations:
        poses = se2_path.poses
        arm = np.empty((len(poses), 6))
        for k, rows in enumerate(se2_path.legs()):
            arm[rows] = arm_q if k == 0 else se2_path.reconfigurations[k - 1].motion.end
        return poses, arm[None]
    if se2_path is not None:
        poses = se2_path.poses
    else:
        points = planned_path.points
        step = np.diff(points, axis=0)
        heading = np.arctan2(step[:, 1], step[:, 0]) if len(step) else np.zeros(0)
        poses = np.column_stack([points, np.r_[heading, heading[-1:] if len(step) else 0.0]])
    qs = np.unique(np.atleast_2d(configurations), axis=0)
    if len(qs) > MAX_CHECKED_CONFIGURATIONS:
        return poses, None  # checked with their swept footprint instead
    return poses, np.repeat(qs[:, None], len(poses), axis=1)


def _se2_legs(se2_path, exact, configurations, arm_q, speed, dt, n):
    """The SE(2) path's legs, split at its arm motions, and its travel time (arm motions
    included). Each pose's clearance is the exact one with the arm its leg has (without arm
    motions: the least over `configurations`)."""
    rcs = se2_path.reconfigurations
    legs, travel = [], 0.0
    for k, rows in enumerate(se2_path.legs()):
        poses, directions = se2_path.poses[rows], se2_path.direction[rows]
        if rcs:
            q = arm_q if k == 0 else rcs[k - 1].motion.end
            clearance = exact.distance(poses, q).distance
        elif len(configurations) <= MAX_CHECKED_CONFIGURATIONS:
            clearance = exact.swept(poses, configurations)
        else:
            # A swept footprint costs a few milliseconds a pose: measured every 5th pose (and
            # the last), each pose given the least of the two measured around it. This only
            # weights the potential in tight places (`LoopConfig.tight_clearance_m`).
            every = np.unique(np.r_[np.arange(0, len(poses), 5), len(poses) - 1])
            measured = exact.swept(poses[every], configurations)
            after = np.minimum(np.searchsorted(every, np.arange(len(poses))), len(every) - 1)
            before = np.maximum(after - 1, 0)
            clearance = np.minimum(measured[before], measured[after])
        timed = TimedPath(poses, directions, TimedPathConfig(speed=speed), clearance)
        rc = rcs[k] if k < len(rcs) else None
        legs.append(_Leg(TimedPathReference(timed, dt, n), poses[-1], rc))
        travel += timed.duration_s + (rc.motion.duration_s if rc is not None else 0.0)
    return legs, travel
