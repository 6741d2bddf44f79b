"""Closed-loop simulation: a global path (SE(2) or Theta*), MPC steps, a sliding window, an arm
schedule."""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from npfield_wb.errors import InputError, require_positive
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.controller import MPC, MPCConfig
from npfield_wb.mpc.dynamics import simulate
from npfield_wb.mpc.providers import PotentialProvider
from npfield_wb.mpc.reference import PolylineReference
from npfield_wb.mpc.safety_filter import SafetyFilter, SafetyFilterConfig
from npfield_wb.mpc.timed_path import TimedPath, TimedPathConfig, TimedPathReference
from npfield_wb.planning.arm_modes import Reconfiguration
from npfield_wb.planning.arm_motion import ArmMotion, ArmMotionPlanner
from npfield_wb.planning.global_path import GlobalPathConfig, plan_global_path
from npfield_wb.planning.path_metrics import path_length, path_metrics
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.se2 import wrap_angle
from npfield_wb.sim.arm_schedule import ArmSchedule
from npfield_wb.sim.clearance import motion_clearance, whole_body_clearance
from npfield_wb.sim.faults import Faults
from npfield_wb.sim.map_events import MapEvent, applied


@dataclass(frozen=True)
class LoopConfig:
    """Settings of the closed loop.

    Attributes:
        speed: reference speed, m/s.
        time_limit_s: simulated seconds before giving up.
        goal_tolerance_m: the goal is reached within this distance.
        goal_tolerance_rad: and, with the SE(2) planner (whose path ends in the goal's
            heading), within this heading of the goal's.
        global_path: how the global path is planned (`planning.global_path`).
        preview_arm: give each horizon stage the footprint of the arm pose it will have
            (False: the current one for the whole horizon, as the paper does).
        time_factor: the run may take this many times the reference's own travel time along
            the global path, when that exceeds `time_limit_s`.
        goal_relax_m: within this distance of the goal a stage's potential weight falls
            linearly, down to `goal_relax_min` at the goal. The potential's tail still pushes
            about 0.5 m away from walls; unrelaxed, a goal near one can not be reached to
            `goal_tolerance_m`, while J_o's steep rise close to contact is kept.
        goal_relax_min: the potential weight's factor at the goal. On an SE(2) path, once the
            robot is within `goal_tolerance_m` of the goal's position, the weight is 0: what
            is left is the plan's last rotation in place to the goal's heading, checked by
            the planner and by the safety filter.
        tight_clearance_m: with the SE(2) planner, a stage whose reference pose has less than
            this exact clearance on the checked plan gets a lower potential weight, linearly
            down to `tight_weight` at no clearance: where the plan passes a gap with
            centimetres to spare, the MPC follows it instead of being pushed back by the
            potential (whose tail reaches about 0.5 m), and the safety filter, not the
            potential, keeps it clear. 0: the weight is not lowered.
        tight_weight: see `tight_clearance_m`.
        lead_m: when the robot falls behind, its reference keeps moving at `speed` up to
            this far (metres of path) ahead of the robot's own place on the path. A reference
            that restarts at the robot every step exerts no more pull on a stalled robot than
            on a moving one, so it stops wherever the potential ahead rises (a doorway);
            the lead's growing tracking error carries it in. 0: always restart at the robot.
        lead_hold_potential: while the last plan's highest stage potential exceeds this, the
            lead shrinks instead of growing, so the pull never outgrows a barrier the plan
            would have to cross. None (default): the lead always grows; the safety filter,
            not the potential, keeps the robot off what it would run into (NPField
            overestimates narrow passages, and a held lead left robots in front of them:
            docs/benchmarks.md, "The MPC").
        progress_m: the progress checker (as Nav2's): a robot that has neither moved this far
            nor turned `progress_rad` within `progress_window_s` of simulated time is stalled;
            the global path is then planned again from where it stands (a recovery).
        progress_rad: see `progress_m`.
        progress_window_s: see `progress_m`.
        max_recoveries: after this many recoveries a stalled run ends (`stalled`). The
            recoveries alternate as Nav2's do: replan from where the robot stands; then back
            up `backup_m` straight (when the exact distance keeps the safety filter's clearance
            along it) and replan; and so on.
        backup_m: metres a back-up recovery reverses.
        replan_period_s: plan the global path again from where the robot stands every this
            many seconds of simulated time (Nav2's default behaviour tree does so at 1 Hz);
            None: only on recoveries. (The path is planned for every arm configuration the
            planner is told of, and the map does not change during a run.)
        reconfigure_within_m: with stowing, a leg that ends in an arm motion is done once the
            robot stands (below 0.05 m/s) within this distance of its end, or reaches it to
            the goal tolerances: the potential, which knows nothing of the coming motion,
            can hold the carried arm short of the place the plan stows it (a learned one
            held it 0.1-0.13 m short in front of a corridor). The motion is planned and
            checked where the robot stands.
        safety_filter: the plan's states within braking distance are checked with the exact
            whole-body distance, with the planned arm, before the plan is sent (see
            `SafetyFilter`). None: the potential alone keeps the robot clear.
    """

    speed: float = 0.6
    time_limit_s: float = 60.0
    goal_tolerance_m: float = 0.1
    goal_tolerance_rad: float = 0.15
    global_path: GlobalPathConfig = field(default_factory=GlobalPathConfig)
    preview_arm: bool = True
    time_factor: float = 3.0
    goal_relax_m: float = 1.0
    goal_relax_min: float = 0.25
    tight_clearance_m: float = 0.5
    tight_weight: float = 0.02
    lead_m: float = 1.5
    lead_hold_potential: float | None = None
    safety_filter: SafetyFilterConfig | None = field(default_factory=SafetyFilterConfig)
    progress_m: float = 0.5
    progress_rad: float = 0.5
    progress_window_s: float = 10.0
    max_recoveries: int = 3
    backup_m: float = 0.3
    replan_period_s: float | None = None
    reconfigure_within_m: float = 0.3

    def __post_init__(self):
        names = ("speed", "time_limit_s", "goal_tolerance_m", "goal_tolerance_rad", "time_factor")
        require_positive(self, (*names, "progress_window_s", "backup_m"), "loop")
        if self.replan_period_s is not None:
            require_positive(self, ("replan_period_s",), "loop")


@dataclass
class Run:
    """What a closed-loop run produced.

    `outcome` is `reached`, `stalled` (no progress after `max_recoveries` recoveries) or
    `timeout`; `global_time_s` is the wall-clock time of all global planning; `replans`
    counts the global plans after the first (recoveries and the replanning period).
    `map_updates` lists the map changes taken during the run: time, events applied, whether
    they blocked the global path, and whether a new one was found.
    `arm_holds` counts the steps a scheduled arm change waited because the new arm would
    have come closer than the safety filter's clearance where the robot stood.
    `clearance_m (T,)` is the exact whole-body distance at each step, `motion_clearance_m
    (T,)` the least along the motion each step drove (from its state to the next), sampled
    every 2 cm / 0.02 rad (`sim.clearance.motion_clearance`; exact below 0.5 m, a lower
    bound above), each on the map as it was then; `contact_unavoidable (T,)` marks touches
    that only obstacles which appeared inside braking distance made. `fallbacks` and
    `brakes (T,)` say which steps fell back and which braked for the safety check.
    `reconfigurations` lists the arm motions made while the base stood still (stowing):
    their start time, base pose, configurations from and to, duration, and the exact
    clearance along the motion (sampled every 0.02 rad of every joint).
    """

    times: np.ndarray
    states: np.ndarray  # (T, 4) x, y, v, theta
    controls: np.ndarray  # (T, 2)
    arm: np.ndarray  # (T, 6)
    global_path: np.ndarray  # (K, 2)
    success: bool
    step_ms: np.ndarray
    solve_ms: np.ndarray
    encode_ms: np.ndarray
    solver_failures: int
    safety_stops: int = 0
    clearance_m: np.ndarray = field(default_factory=lambda: np.empty(0))
    motion_clearance_m: np.ndarray = field(default_factory=lambda: np.empty(0))
    outcome: str = "timeout"
    recoveries: int = 0
    backups: int = 0
    global_time_s: float = 0.0
    replans: int = 0
    reconfigurations: list[dict] = field(default_factory=list)
    arm_holds: int = 0
    map_updates: list[dict] = field(default_factory=list)
    fallbacks: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool))
    brakes: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool))
    contact_unavoidable: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=bool))

    @property
    def contact_m(self) -> np.ndarray:
        """The clearances that decide a touch: along the motion where it was measured, else
        at the steps."""
        return self.motion_clearance_m if len(self.motion_clearance_m) else self.clearance_m

    def metrics(self) -> dict:
        xy = self.states[:, :2]
        return {
            "success": bool(self.success),
            "collision": bool(len(self.contact_m) and self.contact_m.min() < 0),
            "min_clearance_m": float(self.clearance_m.min()) if len(self.clearance_m) else None,
            "min_motion_clearance_m": (
                float(self.contact_m.min()) if len(self.contact_m) else None
            ),
            **path_metrics(xy),
            "time_s": float(self.times[-1]) if len(self.times) else 0.0,
            "steps": len(self.times),
            "step_ms_median": float(np.median(self.step_ms)) if len(self.step_ms) else None,
            "step_ms_p95": float(np.percentile(self.step_ms, 95)) if len(self.step_ms) else None,
            "solve_ms_median": float(np.median(self.solve_ms)) if len(self.solve_ms) else None,
            "encode_ms_median": float(np.median(self.encode_ms)) if len(self.encode_ms) else None,
            "solver_failures": int(self.solver_failures),
            "safety_stops": int(self.safety_stops),
            "global_path_length_m": path_length(self.global_path),
            "outcome": self.outcome,
            "recoveries": int(self.recoveries),
            "backups": int(self.backups),
            "replans": int(self.replans),
            "global_time_s": float(self.global_time_s),
            "arm_holds": int(self.arm_holds),
            "map_updates": len(self.map_updates),
            "reconfigurations": len(self.reconfigurations),
            "reconfiguration_s": float(sum(r["duration_s"] for r in self.reconfigurations)),
            "arm_motion_clearance_m": (
                min(r["min_clearance_m"] for r in self.reconfigurations)
                if self.reconfigurations
                else None
            ),
        }


def run_closed_loop(
    grid: OccupancyGrid,
    robot: WholeBodyRobot,
    provider: PotentialProvider,
    start,
    goal,
    schedule: ArmSchedule,
    mpc_config: MPCConfig | None = None,
    loop: LoopConfig | None = None,
    planned_schedule: ArmSchedule | None = None,
    map_events: Sequence[MapEvent] = (),
    faults: Faults | None = None,
) -> Run:
    """Drive from `start (x, y, theta)` to `goal` along the global path with the MPC.

    With Theta* (`loop.global_path.planner`, or its fallback), the goal's position is what is
    reached (within `loop.goal_tolerance_m`) and the reference's heading follows the path.
    With the SE(2) planner, the reference is the planned poses, timed (`mpc.timed_path`):
    headings, rotations in place and the goal's heading (within `loop.goal_tolerance_rad`)
    are tracked.

    The robot's arm follows `schedule`; the planner is told `planned_schedule` (default: the
    same), so a run planned with one footprint and driven with another shows what the
    footprint is worth.

    With stowing (`loop.global_path.stow`; `schedule` then holds the one carried
    configuration), the plan's arm motions are executed where the plan makes them: the robot
    tracks the path up to the motion's base pose (to `goal_tolerance_m` and
    `goal_tolerance_rad`, or standing within `reconfigure_within_m` of it), stops, and the arm
    follows the timed joint path, planned again and checked at the pose the robot stands at
    (where no motion is clear there, that is a recovery: the path is planned again from that
    pose). Each MPC stage has the footprint of the arm the robot has.

    `map_events` change the map during the run (`sim.map_events`): at each event's time the
    map is replaced, the provider rebuilds what it keeps of it (`update_map`: the grid
    provider the part of its tables the change reaches, NPField its window), and the
    safety filter and the exact checks use the new map. When the rest of the global path no
    longer keeps the safety filter's clearance from the new obstacles, it is planned again
    from where the robot stands, and so it is where cells were freed (a shorter way may have
    opened); where no path exists yet the old one is kept, the safety filter stops the robot
    in front of what blocks it, and the stall recoveries plan again. A path planned after a
    map change gives the run `time_factor` times its travel time from then on.

    `faults` injects faults for soak tests (`sim.faults`): failed solves, NaN parameters,
    overruns, a pose the controller sees off by noise and drift (the robot moves as the true
    one does), obstacles that appear ahead, an arm that changes without the planner being
    told (the controller then gives every stage the arm the robot has).

    The simulated robot applies the first control of each plan. Every step, the provider
    computes its parameters from the window around the current pose (what lies outside the
    window is unknown to the potential, which treats it as free: the window is placed ahead of
    the robot so that the horizon and the arm's reach lie inside it).

    Raises:
        InputError: an arm configuration in self-collision or under the ground margin, no
            global path between start and goal for the robot's footprints, or stowing with an
            arm schedule.
    """
    stow = loop.global_path.stow if loop is not None else None
    if stow is not None and (len(schedule.times) > 1 or planned_schedule is not None):
        raise InputError("stowing the arm needs one carried arm configuration, not an arm schedule")
    planned = planned_schedule or schedule
    for q in np.unique(np.vstack([schedule.configurations, planned.configurations]), axis=0):
        robot.require_valid(q)
    mpc_config = mpc_config or MPCConfig()
    loop = loop or LoopConfig()
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    se2 = False  # whether the current global path is the SE(2) planner's (with headings)
    dt, n = mpc_config.dt, mpc_config.horizon

    exact = WholeBodyDistance(robot, grid)
    arm_q = schedule.at(0.0).copy()  # the arm's configuration now
    path_check = None  # the global path's poses and arms, to see whether a map change blocks it
    arm_planner = None if stow is None else ArmMotionPlanner(robot, exact.obstacles, stow.motion)

    def plan_from(pose: np.ndarray):
        """The global path from `pose (3,)`, its legs and its travel time."""
        # Sized for the footprints the planner is told of, like the potential, and for the
        # arm the robot has, should that be another (changed without the planner told).
        told = planned.configurations
        if not np.any(np.all(told == arm_q, axis=1)):
            told = np.vstack([told, arm_q])
        planned_path = plan_global_path(
            grid,
            robot,
            pose,
            goal,
            told,
            loop.global_path,
            start_arm=arm_q if stow is not None else None,
        )
        nonlocal se2, path_check
        se2 = planned_path.se2 is not None
        path_check = _path_poses(planned_path, told, arm_q)
        if se2:
            return planned_path.points, *_se2_legs(
                planned_path.se2, exact, told, arm_q, loop.speed, dt, n
            )
        points = planned_path.points
        follower = PolylineReference(points, loop.speed, dt, n, loop.lead_m)
        return points, [_Leg(follower, goal)], path_length(points) / loop.speed

    began = time.perf_counter()
    path, legs, travel_s = plan_from(start)
    planned_travel_s = travel_s
    follower = legs[0].follower
    global_time_s = time.perf_counter() - began

    def replan(pose: np.ndarray) -> bool:
        """Plan again from `pose`; whether a path was found (else the old one is kept)."""
        nonlocal path, legs, follower, global_time_s, replans, planned_at, planned_travel_s
        replans += 1
        planned_at = t
        began = time.perf_counter()
        try:
            path, legs, planned_travel_s = plan_from(pose)
            follower = legs[0].follower
            mpc.reset()
            found = True
        except InputError:
            found = False  # no path from here: keep the old one, the next stall counts too
        global_time_s += time.perf_counter() - began
        return found

    def backup_path(pose: np.ndarray, q: np.ndarray) -> TimedPath | None:
        """Straight back by `backup_m` from `pose`, if the exact distance keeps the safety
        filter's clearance (or 0) all along it, every 2 cm."""
        steps = max(2, math.ceil(loop.backup_m / 0.02) + 1)
        back = np.linspace(0.0, loop.backup_m, steps)[:, None]
        poses = np.column_stack(
            [pose[:2] - back * [math.cos(pose[2]), math.sin(pose[2])], np.full(steps, pose[2])]
        )
        needed = 0.0 if loop.safety_filter is None else loop.safety_filter.clearance_m
        if exact.distance(poses[1:], q).distance.min() < needed:
            return None
        directions = np.r_[0, np.full(steps - 1, -1)]
        return TimedPath(poses, directions, TimedPathConfig(speed=min(loop.speed, 0.3)))

    def arm_now(at: float) -> np.ndarray:
        """The arm's configuration now (outside arm motions)."""
        return arm_q

    mpc = MPC(provider, mpc_config)
    safety = None if loop.safety_filter is None else SafetyFilter(robot, grid, loop.safety_filter)
    provider.reset()
    state = np.array([start[0], start[1], 0.0, start[2]])
    vehicle = mpc_config.vehicle()
    times, states, controls, arms = [], [], [], []
    step_ms, solve_ms, encode_ms = [], [], []
    failures = 0
    brakes = 0
    success = False
    step = 0
    t = 0.0
    hold_lead = False
    time_limit = max(loop.time_limit_s, loop.time_factor * travel_s)
    outcome = "timeout"
    recoveries = backups = replans = 0
    planned_at = 0.0  # simulated time of the last global plan
    backing_up = None  # the pose a back-up in progress ends at
    progress_pose, progress_t = state[[0, 1, 3]].copy(), 0.0
    reconfigurations: list[dict] = []
    moving: tuple[ArmMotion, float] | None = None  # the arm motion under way, since when
    arm_holds = 0  # steps a scheduled arm change was held for want of clearance

    def arrived(at: np.ndarray, heading: bool) -> bool:
        return bool(
            np.linalg.norm(seen[:2] - at[:2]) <= loop.goal_tolerance_m
            and (not heading or abs(float(wrap_angle(seen[3] - at[2]))) <= loop.goal_tolerance_rad)
        )

    def record(control: np.ndarray, arm: np.ndarray, fallback=False, braked=False) -> None:
        times.append(t)
        states.append(state.copy())
        controls.append(control)
        arms.append(arm)
        flags.append((fallback, braked))

    flags: list[tuple[bool, bool]] = []  # per recorded step: fell back, braked
    periods = [(0, grid)]  # (first step, map) for each map the run had
    inside_braking: list[MapEvent] = []  # appeared where the robot could not stop before
    front_m = max(float(robot.footprint(q).bbox[2]) for q in planned.configurations)

    pending = sorted(map_events, key=lambda e: e.time_s)
    map_updates: list[dict] = []
    while t <= time_limit:
        # What the controller sees of the robot (the truth, unless faults perturb it).
        seen = state if faults is None else faults.measured(step, t, dt, state)
        pose = seen[[0, 1, 3]]
        if faults is not None:
            braking_m = state[2] ** 2 / (2 * mpc_config.a_max) + abs(state[2]) * dt
            appearing = faults.obstacle(step, t, seen, path, braking_m, front_m)
            pending = sorted([*pending, *appearing], key=lambda e: e.time_s)
        if pending and pending[0].time_s <= t + 1e-9:
            due = [e for e in pending if e.time_s <= t + 1e-9]
            pending = pending[len(due) :]
            before = grid
            grid = applied(grid, due)
            periods.append((step, grid))
            # An obstacle that appears closer than the robot can stop (keeping the filter's
            # clearance) is unavoidable: its touches are not the controller's.
            braking_m = state[2] ** 2 / (2 * mpc_config.a_max) + abs(state[2]) * dt
            for event in due:
                new = applied(before, [event]).blocked & ~before.blocked
                if event.appear and new.any():
                    alone = OccupancyGrid(new, grid.resolution, grid.origin)
                    d_new = (
                        WholeBodyDistance(robot, alone)
                        .distance(state[None, [0, 1, 3]], arm_q)
                        .distance[0]
                    )
                    needed = 0.0 if loop.safety_filter is None else loop.safety_filter.clearance_m
                    if d_new < braking_m + needed:
                        inside_braking.append(event)
            exact = WholeBodyDistance(robot, grid)
            if safety is not None:
                safety = SafetyFilter(robot, grid, loop.safety_filter)
            if arm_planner is not None:
                arm_planner = ArmMotionPlanner(robot, exact.obstacles, stow.motion)
            if provider.update_map(grid):
                mpc = MPC(provider, mpc_config)
            poses, path_arms = path_check
            ahead = int(np.argmin(np.linalg.norm(poses[:, :2] - pose[:2], axis=1)))
            needed = 0.0 if safety is None else safety.config.clearance_m
            blocked = any(
                exact.along(poses[ahead:], arms[ahead:]).distance.min() < needed
                for arms in path_arms
            )
            # Freed cells may open a shorter way (the obstacle that forced a detour left).
            opened = any(not e.appear for e in due)
            found = replan(pose) if blocked or opened else False
            if found:
                # The run may take its time factor over the new path from here.
                time_limit = max(time_limit, t + loop.time_factor * planned_travel_s)
            map_updates.append(
                {"time_s": t, "events": len(due), "blocked": blocked, "replanned": found}
            )
        if moving is not None:
            motion, since = moving
            if t - since < motion.duration_s - 1e-9:
                # The base holds still while the arm moves.
                a_max = mpc_config.a_max
                hold = np.array([float(np.clip(-state[2] / dt, -a_max, a_max)), 0.0])
                record(hold, motion.at(t - since))
                state = simulate(vehicle, state, hold[None], dt)[-1]
                step += 1
                t = round(step * dt, 9)
                continue
            arm_q, moving = motion.end.copy(), None
            legs.pop(0)
            follower = legs[0].follower
            mpc.reset()
            progress_pose, progress_t = pose.copy(), t
        if stow is None and safety is not None:
            # A scheduled arm change is made only where the new arm keeps the safety filter's
            # clearance at the pose the robot has then (the robot may stand off the plan);
            # until then the arm holds.
            wanted = schedule.at(t)
            if not np.array_equal(wanted, arm_q):
                if exact.distance(pose[None], wanted).distance[0] >= safety.config.clearance_m:
                    arm_q = wanted.copy()
                else:
                    arm_holds += 1
        elif stow is None:
            arm_q = schedule.at(t).copy()
        leg = legs[0]
        if leg.reconfiguration is None and arrived(goal, se2):
            success = True
            outcome = "reached"
            break
        standing = abs(seen[2]) <= 0.05
        if (
            leg.reconfiguration is not None
            and standing
            and (
                arrived(leg.end, True)
                or np.linalg.norm(seen[:2] - leg.end[:2]) <= loop.reconfigure_within_m
            )
        ):
            target = leg.reconfiguration.motion.end
            motion = arm_planner.plan(pose, arm_q, target)
            if motion is not None:
                moving = (motion, t)
                reconfigurations.append(
                    {
                        "time_s": t,
                        "pose": pose.tolist(),
                        "from": arm_q.tolist(),
                        "to": motion.end.tolist(),
                        "duration_s": motion.duration_s,
                        "min_clearance_m": float(exact.moving(pose, motion.samples(0.02)).min()),
                    }
                )
                continue
            # No clear arm motion where the robot stands: a recovery, planned from here.
            if recoveries >= loop.max_recoveries:
                outcome = "stalled"
                break
            recoveries += 1
            replan(pose)
            progress_pose, progress_t = pose.copy(), t
        moved = np.hypot(*(pose[:2] - progress_pose[:2]))
        turned = abs(float(wrap_angle(pose[2] - progress_pose[2])))
        if moved >= loop.progress_m or turned >= loop.progress_rad:
            progress_pose, progress_t = pose.copy(), t
        elif t - progress_t >= loop.progress_window_s:
            if recoveries >= loop.max_recoveries:
                outcome = "stalled"
                break
            recoveries += 1
            progress_pose, progress_t = pose.copy(), t
            # As Nav2's recovery sequence: replan first; on the next stall, back up, then replan.
            backup = backup_path(pose, arm_now(t)) if recoveries % 2 == 0 else None
            if backup is not None:
                backups += 1
                follower, backing_up = TimedPathReference(backup, dt, n), backup.poses[-1]
                mpc.reset()
            else:
                replan(pose)
        if backing_up is not None and np.hypot(*(pose[:2] - backing_up[:2])) <= 0.05:
            backing_up = None
            replan(pose)
        if (
            loop.replan_period_s is not None
            and backing_up is None
            and t - planned_at >= loop.replan_period_s - 1e-9
        ):
            replan(pose)
        started = time.perf_counter()
        if stow is not None:
            stage_arm = np.repeat(arm_q[None], n, axis=0)
        else:
            stage_times = np.round(t + dt * np.arange(n), 9) if loop.preview_arm else np.full(n, t)
            stage_arm = np.stack([planned.at(s) for s in stage_times])
            if not np.array_equal(arm_q, schedule.at(t)) or not np.array_equal(
                arm_q, planned.at(t)
            ):
                # A held change: the robot drives on with the arm it has, to where the new
                # one fits (previewing the new arm there would hold it where it stands). An
                # arm that changed without the planner being told: the arm the robot has.
                stage_arm[:] = arm_q
        params = provider.step_parameters(grid, pose, stage_arm)
        if faults is not None:
            params = dataclasses.replace(params, stage=faults.parameters(step, params.stage))
        reference = follower.next(seen, hold_lead)
        # The leg's end: the goal, or the pose where the arm is to move.
        end = goal if legs[0].reconfiguration is None else legs[0].end
        to_goal = np.linalg.norm(reference[1:, :2] - end[:2], axis=1)
        relax = np.clip(to_goal / max(loop.goal_relax_m, 1e-9), loop.goal_relax_min, 1.0)
        if loop.tight_clearance_m > 0 and isinstance(follower, TimedPathReference):
            room = np.clip(follower.clearance()[1:] / loop.tight_clearance_m, 0.0, 1.0)
            relax = relax * (loop.tight_weight + (1.0 - loop.tight_weight) * room)
        if se2 and np.linalg.norm(seen[:2] - end[:2]) <= loop.goal_tolerance_m:
            # Only the goal's heading is left: the plan's last rotation in place, which its
            # check and the safety filter keep clear; a potential that rises as the arm turns
            # (a learned one, wrong by centimetres) would hold the robot short of it.
            relax = np.zeros_like(relax)
        check, check_step = None, (0.02, 0.02)
        if safety is not None:
            # The arm of stage k is the arm the robot has while it drives step k.
            check = lambda s, k, arm=stage_arm, f=safety: f.blocks(s, arm[k], k)  # noqa: E731
            check_step = (safety.config.step_m, safety.config.step_rad)
        fault = None if faults is None else faults.solver_fault(step)
        plan = mpc.solve(seen, reference, params, relax, check, check_step, fault)
        step_ms.append((time.perf_counter() - started) * 1e3)
        solve_ms.append(plan.solve_s * 1e3)
        encode_ms.append(params.encode_s * 1e3)
        failures += int(plan.fallback)
        brakes += int(plan.braked)
        hold_lead = bool(
            loop.lead_hold_potential is not None
            and len(plan.potential)
            and plan.potential.max() > loop.lead_hold_potential
        )
        record(plan.controls[0].copy(), arm_now(t).copy(), plan.fallback, plan.braked)
        state = simulate(vehicle, state, plan.controls[:1], dt)[-1]
        step += 1
        t = round(step * dt, 9)  # no drift from summing dt
    record(np.zeros(2), arm_now(t).copy() if moving is None else moving[0].at(t - moving[1]))
    run = Run(
        times=np.array(times),
        states=np.array(states),
        controls=np.array(controls),
        arm=np.array(arms),
        global_path=path,
        success=success,
        step_ms=np.array(step_ms),
        solve_ms=np.array(solve_ms),
        encode_ms=np.array(encode_ms),
        solver_failures=failures,
        safety_stops=brakes,
        outcome=outcome,
        recoveries=recoveries,
        backups=backups,
        global_time_s=global_time_s,
        replans=replans,
        reconfigurations=reconfigurations,
        arm_holds=arm_holds,
        map_updates=map_updates,
        fallbacks=np.array([f for f, _ in flags]),
        brakes=np.array([b for _, b in flags]),
    )
    _measure(run, robot, periods, inside_braking, vehicle, dt)
    return run


def _measure(run: Run, robot, periods, inside_braking, vehicle, dt) -> None:
    """The run's exact clearances, each step on the map it had: at the steps, along the
    motion (sampled), the least along each step, and which touches only obstacles that
    appeared inside braking distance made."""
    ends = [first for first, _ in periods[1:]] + [len(run.times) - 1]
    at_steps = np.full(len(run.times), np.inf)
    along = np.full(len(run.times), np.inf)
    # The step a change happened at is measured on both maps and keeps the least value.
    for (first, grid), last in zip(periods, ends, strict=True):
        rows = slice(first, last + 1)
        states, arm = run.states[rows], run.arm[rows]
        d = whole_body_clearance(robot, grid, states, arm).distance
        at_steps[rows] = np.minimum(at_steps[rows], d)
        d = motion_clearance(
            robot, grid, states, run.controls[rows], arm, vehicle, dt, per_step=True
        )
        along[rows] = np.minimum(along[rows], d)
    run.clearance_m = at_steps
    run.motion_clearance_m = along
    run.contact_unavoidable = np.zeros(len(run.times), dtype=bool)
    touching = np.flatnonzero(along < 0)
    if len(touching) and inside_braking:
        for (first, grid), last in zip(periods, ends, strict=True):
            rows = touching[(touching >= first) & (touching <= last)]
            if len(rows) == 0:
                continue
            vanished = [dataclasses.replace(e, appear=False) for e in inside_braking]
            without = applied(grid, vanished)
            for k in rows:
                d = motion_clearance(
                    robot,
                    without,
                    run.states[k : k + 2],
                    run.controls[k : k + 2],
                    run.arm[k : k + 2],
                    vehicle,
                    dt,
                )
                run.contact_unavoidable[k] = d.min() >= 0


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
        else:
            clearance = np.min([exact.distance(poses, q).distance for q in configurations], axis=0)
        timed = TimedPath(poses, directions, TimedPathConfig(speed=speed), clearance)
        rc = rcs[k] if k < len(rcs) else None
        legs.append(_Leg(TimedPathReference(timed, dt, n), poses[-1], rc))
        travel += timed.duration_s + (rc.motion.duration_s if rc is not None else 0.0)
    return legs, travel
