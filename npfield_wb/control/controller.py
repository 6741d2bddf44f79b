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

import numpy as np

from npfield_wb.control.arm_execution import ArmExecution
from npfield_wb.control.arm_schedule import ArmSchedule, validate_schedule
from npfield_wb.control.command import Command
from npfield_wb.control.global_planning import GlobalPlanning
from npfield_wb.control.loop_config import LoopConfig
from npfield_wb.control.path_legs import Leg
from npfield_wb.control.recovery import ProgressChecker, Recoveries
from npfield_wb.errors import InputError, NoPathError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.providers import PotentialProvider
from npfield_wb.mpc.safety_filter import SafetyFilter
from npfield_wb.mpc.solver import MPC, MPCConfig, Plan
from npfield_wb.mpc.timed_path import TimedPathReference
from npfield_wb.planning.arm_motion import ArmMotionPlanner
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.se2 import as_poses, wrap_angle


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
        self.stow = self.config.global_path.stow
        self.planning = GlobalPlanning(
            robot, self.config, self.mpc_config.horizon, self.mpc_config.dt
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
        self.arm = ArmExecution(robot, self.config, self.mpc_config.horizon, self.mpc_config.dt)
        self.goal: np.ndarray | None = None
        self.path = np.empty((0, 2))  # the global path's points
        self.legs: list[Leg] = []
        self.follower = None
        self.travel_s = 0.0  # the current global path's travel time at the reference speed
        self.global_time_s = 0.0
        self.replans = 0
        self.failures = self.brakes = self.tracking_plans = 0
        self.distinct_stage_arms = 0  # the most distinct arms one step's stages had
        self.reconfigurations: list[dict] = []
        self.map_updates: list[dict] = []
        # Every global path followed: when and from where it was planned, and its points.
        self.plans: list[dict] = []
        self._planned_at = 0.0
        self.progress = ProgressChecker(self.config)
        self.recovery = Recoveries(self.config)
        self._hold_lead = False
        self._t = 0.0
        self._window_wait_s = 1.0  # sim seconds before the next try at a longer window

    @property
    def recoveries(self) -> int:
        """Recoveries made so far (`control.recovery`)."""
        return self.recovery.count

    @property
    def backups(self) -> int:
        """Back-ups among them."""
        return self.recovery.backups

    @property
    def kept_m(self) -> float:
        """Metres of exact clearance the controller keeps: the safety filter's, or 0."""
        c = self.config.safety_filter
        return 0.0 if c is None else c.clearance_m

    def arm_at(self, t: float) -> np.ndarray:
        """`(6,)` the arm's configuration at time `t`: along an arm motion under way, the
        interpolated one; else the arm the robot has."""
        return self.arm.at(t)

    @property
    def arm_q(self) -> np.ndarray | None:
        """`(6,)` the arm's configuration now (None before `set_arm`)."""
        return self.arm.q

    @property
    def schedule(self) -> ArmSchedule | None:
        return self.arm.schedule

    @property
    def planned(self) -> ArmSchedule | None:
        """The arm schedule the planner and the potential are told."""
        return self.arm.planned

    @property
    def arm_holds(self) -> int:
        return self.arm.holds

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
        self.arm.set(schedule, planned, self._t, self.exact.obstacles, self.kept_m)
        if schedule.moving:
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
        self._record_plan(start)
        self.progress.reset(start, self._t)
        self.recovery.cleared_until = -math.inf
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
        self.arm.map_changed(self.exact.obstacles)
        # The solver evaluates the potential through the provider, so it keeps its warm start.
        self.provider.update_map(grid)
        blocked = self.planning.blocked(self.exact, pose, self.kept_m)
        found = self._replan(pose) if self.goal is not None and (blocked or freed) else False
        update = {"time_s": self._t, "blocked": blocked, "replanned": found}
        self.map_updates.append(update)
        return update

    # --- the tick ---------------------------------------------------------------------------

    def step(self, pose, v: float, t: float, fault: str | None = None) -> Command:
        """One tick at time `t` (seconds) with the robot at `pose (x, y, theta)` moving at
        `v` m/s. `fault` injects a solver failure for soak tests (`MPC.solve`).

        In order, as a Nav2 navigator runs its servers: an arm motion under way holds the
        base; the arm follows its schedule; the goal or a leg's arm motion is reached; the
        progress checker and the recoveries; the replans that are due; the MPC's plan."""
        started, planned_before = time.perf_counter(), self.global_time_s
        pose = as_poses(np.reshape(pose, (1, -1)), "the pose")[0]
        if not (math.isfinite(v) and math.isfinite(t)):
            raise InputError(f"the speed v and the time t must be finite, got {v} and {t}")
        self._t = float(t)
        seen = np.array([pose[0], pose[1], float(v), pose[2]])
        if self.goal is None or not self.legs:
            return self._still(seen, "no_path")
        if self.arm.moving is not None:
            motion, since = self.arm.moving
            if t - since < motion.duration_s - 1e-9:
                return self._holding(seen, motion.at(t - since))
            self._end_arm_motion(pose, t)
        self.arm.follow(pose, t, self.exact, self.safety, self.kept_m)
        leg = self.legs[0]
        if leg.reconfiguration is None and self._arrived(seen, self.goal, self.se2):
            return self._still(seen, "reached")
        if leg.reconfiguration is not None and self._at_leg_end(seen, leg):
            command = self._reconfigure(seen, pose, t, leg)
            if command is not None:
                return command
        if self.progress.stalled(pose, t) and not self._recover(pose, t):
            return self._still(seen, "stalled")
        if self.recovery.backed_up(pose):
            self._replan(pose)
        self._replan_when_due(pose, t)
        plan, params = self._plan(seen, pose, t, fault)
        return self._command(seen, plan, params, started, planned_before)

    # --- the roles of the tick --------------------------------------------------------------

    def _end_arm_motion(self, pose: np.ndarray, t: float) -> None:
        """An arm motion that is over: the arm has its new configuration, the next leg
        begins."""
        self.arm.end_motion()
        self.legs.pop(0)
        self.follower = self.legs[0].follower
        self.mpc.reset()
        self.progress.reset(pose, t)

    def _at_leg_end(self, seen: np.ndarray, leg: Leg) -> bool:
        """Whether the robot stands where the leg's arm motion is to be made."""
        near = np.linalg.norm(seen[:2] - leg.end[:2]) <= self.config.reconfigure_within_m
        return abs(seen[2]) <= 0.05 and (self._arrived(seen, leg.end, True) or near)

    def _reconfigure(self, seen, pose, t, leg: Leg) -> Command | None:
        """Start the leg's arm motion, planned and checked where the robot stands; where none
        is clear, a recovery (planned from here): None, or the command that ends the run."""
        motion = self.arm_planner.plan(pose, self.arm_q, leg.reconfiguration.motion.end)
        if motion is not None:
            self.arm.moving = (motion, t)
            self.reconfigurations.append(
                {
                    "time_s": t,
                    "pose": pose.tolist(),
                    "from": self.arm_q.tolist(),
                    "to": motion.end.tolist(),
                    "duration_s": motion.duration_s,
                    "min_clearance_m": float(self.exact.moving(pose, motion.samples(0.02)).min()),
                }
            )
            return self._holding(seen, motion.at(0.0))
        if self.recovery.exhausted:
            return self._still(seen, "stalled")
        self.recovery.begin(t, clear_potential=False)
        self._replan(pose)
        self.progress.reset(pose, t)
        return None

    def _recover(self, pose: np.ndarray, t: float) -> bool:
        """A stall's recovery (`control.recovery`): replan, or back up where it is a back-up's
        turn and one is clear; False where none is left."""
        if self.recovery.exhausted:
            return False
        backing = self.recovery.begin(t, clear_potential=self.safety is not None)
        self.progress.reset(pose, t)
        backup = (
            self.recovery.back_up(pose, self.arm_q, self.exact, self.kept_m) if backing else None
        )
        if backup is not None:
            self.follower = TimedPathReference(backup, self.mpc_config.dt, self.mpc_config.horizon)
            self.mpc.reset()
        else:
            self._replan(pose)
        return True

    def _replan_when_due(self, pose: np.ndarray, t: float) -> None:
        """The periodic replan (`LoopConfig.replan_period_s`), or a moving arm's next window
        once it nears the end of what the path was planned for; not while backing up."""
        c, n, dt = self.config, self.mpc_config.horizon, self.mpc_config.dt
        if self.recovery.backing_up is not None:
            return
        if c.replan_period_s is not None and t - self._planned_at >= c.replan_period_s - 1e-9:
            self._replan(pose)
        elif (
            self.schedule.moving
            and self.arm.clock >= self.arm.until - n * dt
            and t - self.planning.window_tried_at >= self._window_wait_s - 1e-9
        ):
            # Tries that find none wait twice as long each time (up to 8 s), so a waiting arm
            # does not keep the planner busy.
            found = self._replan(pose, longer_window=True)
            self._window_wait_s = 1.0 if found else min(2 * self._window_wait_s, 8.0)

    def _plan(self, seen, pose, t, fault):
        """The MPC's plan of the tick, with the stages' arms, the potential's parameters and
        weights, and the safety filter's check; and the parameters."""
        stage_arm = self.arm.stage_arms(t)
        distinct = len(np.unique(stage_arm, axis=0))
        self.distinct_stage_arms = max(self.distinct_stage_arms, distinct)
        params = self.provider.step_parameters(self.grid, pose, stage_arm)
        reference = self.follower.next(seen, self._hold_lead)
        relax = self._relax(seen, reference, t)
        check, check_step = None, (0.02, 0.02)
        if self.safety is not None:
            # The arm of stage k is the arm the robot has while it drives step k; a moving
            # arm's samples keep how far it moves in the step more.
            moved = self.arm.motion_m(stage_arm)
            check = lambda s, k, arm=stage_arm, f=self.safety, m=moved: f.blocks(  # noqa: E731
                s, arm[k], k, m[k]
            )
            check_step = (self.safety.config.step_m, self.safety.config.step_rad)
        plan = self.mpc.solve(seen, reference, params, relax, check, check_step, fault)
        self.failures += int(plan.fallback)
        self.brakes += int(plan.braked)
        self.tracking_plans += int(plan.tracking)
        c = self.config
        self._hold_lead = plan.braked or bool(
            c.lead_hold_potential is not None
            and len(plan.potential)
            and plan.potential.max() > c.lead_hold_potential
        )
        return plan, params

    def _command(self, seen, plan: Plan, params, started: float, planned_before: float) -> Command:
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

    def _relax(self, seen: np.ndarray, reference: np.ndarray, t: float) -> np.ndarray:
        """`(N,)` factors on the potential's weight of stages 1..N (see `LoopConfig`)."""
        c = self.config
        if t < self.recovery.cleared_until:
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

    def _record_plan(self, pose: np.ndarray) -> None:
        self.plans.append(
            {"time_s": self._t, "pose": np.asarray(pose, float).tolist(), "points": self.path}
        )

    def _plan_from(self, pose: np.ndarray, longer_window: bool = False):
        """The global path from `pose (3,)`, its legs and its travel time
        (`GlobalPlanning.plan`)."""
        return self.planning.plan(
            self.grid, self.exact, pose, self.goal, self.arm, self._t, longer_window
        )

    @property
    def se2(self) -> bool:
        """Whether the current global path is the SE(2) planner's."""
        return self.planning.se2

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
            self._record_plan(pose)
            found = True
            if longer_window:
                self.replans += 1
                self._planned_at = self._t
        except NoPathError:
            found = False  # no path from here: keep the old one, the next stall counts too
        self.global_time_s += time.perf_counter() - began
        return found
