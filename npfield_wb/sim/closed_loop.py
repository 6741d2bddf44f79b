"""Closed-loop simulation around the embeddable controller (`control.controller`): the plant,
map changes and injected faults, the run's record and its exact clearance."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.control.controller import Controller, LoopConfig
from npfield_wb.errors import InputError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.dynamics import simulate
from npfield_wb.mpc.providers import PotentialProvider
from npfield_wb.mpc.solver import MPCConfig
from npfield_wb.planning.path_metrics import path_length, path_metrics
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.clearance import motion_clearance, whole_body_clearance
from npfield_wb.sim.faults import Faults, FaultyPotential
from npfield_wb.sim.map_events import MapEvent, applied

__all__ = ["LoopConfig", "Run", "run_closed_loop"]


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
    `brakes (T,)` say which steps fell back and which braked for the safety check;
    `tracking_plans` counts the steps whose plan the safety filter refused and which drove
    the step solved again without the potential (`MPCConfig.tracking_retry`).
    `reconfigurations` lists the arm motions made while the base stood still (stowing):
    their start time, base pose, configurations from and to, duration, and the exact
    clearance along the motion (sampled every 0.02 rad of every joint).
    `provider` holds what the potential provider reports (`PotentialProvider.stats`: with a
    moving arm, NPField's start-up encoding, the grid provider's tables built and their
    seconds), and `distinct_stage_arms` the most distinct arm configurations one step's
    stages had. `plans` lists every global path the run followed, in order: the time and
    pose it was planned from, and its points `(K, 2)`.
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
    tracking_plans: int = 0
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
    provider: dict = field(default_factory=dict)
    distinct_stage_arms: int = 0
    plans: list[dict] = field(default_factory=list)

    @property
    def contact_m(self) -> np.ndarray:
        """The clearances that decide a touch: along the motion where it was measured, else
        at the steps."""
        return self.motion_clearance_m if len(self.motion_clearance_m) else self.clearance_m

    def metrics(self) -> dict:
        return {
            "success": bool(self.success),
            "collision": bool(len(self.contact_m) and self.contact_m.min() < 0),
            "min_clearance_m": float(self.clearance_m.min()) if len(self.clearance_m) else None,
            "min_motion_clearance_m": (
                float(self.contact_m.min()) if len(self.contact_m) else None
            ),
            **path_metrics(self.states[:, [0, 1, 3]]),
            "time_s": float(self.times[-1]) if len(self.times) else 0.0,
            "steps": len(self.times),
            "step_ms_median": float(np.median(self.step_ms)) if len(self.step_ms) else None,
            "step_ms_p95": float(np.percentile(self.step_ms, 95)) if len(self.step_ms) else None,
            "solve_ms_median": float(np.median(self.solve_ms)) if len(self.solve_ms) else None,
            "encode_ms_median": float(np.median(self.encode_ms)) if len(self.encode_ms) else None,
            "solver_failures": int(self.solver_failures),
            "safety_stops": int(self.safety_stops),
            "tracking_plans": int(self.tracking_plans),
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
            "distinct_stage_arms": int(self.distinct_stage_arms),
            **{f"provider_{k}": v for k, v in self.provider.items()},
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
    loop = loop or LoopConfig()
    mpc_config = mpc_config or MPCConfig()
    dt = mpc_config.dt
    if faults is not None:
        provider = FaultyPotential(provider, faults)
    if not isinstance(schedule, ArmSchedule):
        schedule = ArmSchedule.constant(robot.validate_q(schedule))  # as `Controller.set_arm`
    for event in map_events:
        if not isinstance(event, MapEvent):
            raise InputError(f"a map event must be a sim.map_events.MapEvent, got {event!r}")
    controller = Controller(grid, robot, provider, mpc_config, loop)
    controller.set_arm(schedule, planned_schedule)
    start = np.asarray(start, dtype=float)
    controller.set_goal(goal, start)
    time_limit = max(loop.time_limit_s, loop.time_factor * controller.travel_s)
    state = np.array([start[0], start[1], 0.0, start[2]])
    vehicle = mpc_config.vehicle()
    times, states, controls, arms, flags = [], [], [], [], []
    step_ms, solve_ms, encode_ms = [], [], []
    outcome, step, t = "timeout", 0, 0.0
    periods = [(0, grid)]  # (first step, map) for each map the run had
    inside_braking: list[MapEvent] = []  # appeared where the robot could not stop before
    front_m = max(float(robot.footprint(q).bbox[2]) for q in controller.planned.configurations)
    pending = sorted(map_events, key=lambda e: e.time_s)
    command = None
    while t <= time_limit:
        # What the controller sees of the robot (the truth, unless faults perturb it).
        seen = state if faults is None else faults.measured(step, t, dt, state)
        if faults is not None:
            faults.step = step
            braking_m = _braking_m(state, mpc_config)
            appearing = faults.obstacle(step, t, seen, controller.path, braking_m, front_m)
            pending = sorted([*pending, *appearing], key=lambda e: e.time_s)
        if pending and pending[0].time_s <= t + 1e-9:
            due = [e for e in pending if e.time_s <= t + 1e-9]
            pending = pending[len(due) :]
            before, grid = grid, applied(grid, due)
            periods.append((step, grid))
            inside_braking += _inside_braking(robot, before, due, state, controller, mpc_config)
            update = controller.update_map(grid, seen[[0, 1, 3]], t)
            update["events"] = len(due)
            if update["replanned"]:
                # The run may take its time factor over the new path from here.
                time_limit = max(time_limit, t + loop.time_factor * controller.travel_s)
        fault = None if faults is None else faults.solver_fault(step)
        command = controller.step(seen[[0, 1, 3]], seen[2], t, fault)
        if command.status in ("reached", "stalled"):
            outcome = command.status
            break
        times.append(t)
        states.append(state.copy())
        controls.append(command.control)
        arms.append(command.arm)
        plan = command.plan
        flags.append((False, False) if plan is None else (plan.fallback, plan.braked))
        if plan is not None:
            step_ms.append(command.step_s * 1e3)
            solve_ms.append(plan.solve_s * 1e3)
            encode_ms.append(command.encode_s * 1e3)
        state = simulate(vehicle, state, command.control[None], dt)[-1]
        step += 1
        t = round(step * dt, 9)  # no drift from summing dt
    times.append(t)
    states.append(state.copy())
    controls.append(np.zeros(2))
    arms.append(controller.arm_at(t))
    flags.append((False, False))
    run = Run(
        times=np.array(times),
        states=np.array(states),
        controls=np.array(controls),
        arm=np.array(arms),
        global_path=controller.path,
        success=outcome == "reached",
        step_ms=np.array(step_ms),
        solve_ms=np.array(solve_ms),
        encode_ms=np.array(encode_ms),
        solver_failures=controller.failures,
        safety_stops=controller.brakes,
        tracking_plans=controller.tracking_plans,
        outcome=outcome,
        recoveries=controller.recoveries,
        backups=controller.backups,
        global_time_s=controller.global_time_s,
        replans=controller.replans,
        reconfigurations=controller.reconfigurations,
        arm_holds=controller.arm_holds,
        map_updates=controller.map_updates,
        fallbacks=np.array([f for f, _ in flags]),
        brakes=np.array([b for _, b in flags]),
        provider=provider.stats(),
        distinct_stage_arms=controller.distinct_stage_arms,
        plans=controller.plans,
    )
    _measure(run, robot, periods, inside_braking, vehicle, dt, schedule.moving)
    return run


def _braking_m(state: np.ndarray, mpc_config: MPCConfig) -> float:
    """Metres the robot at `state (4,)` travels before it stands: a control step's latency,
    then braking as hard as allowed."""
    v = abs(float(state[2]))
    return v**2 / (2 * mpc_config.a_max) + v * mpc_config.dt


def _inside_braking(robot, before, due, state, controller, mpc_config) -> list[MapEvent]:
    """The events of `due` whose new cells appeared closer to the robot (truly at `state`)
    than it can stop in, keeping the safety filter's clearance: their touches are not the
    controller's."""
    needed = _braking_m(state, mpc_config) + controller.kept_m
    out = []
    for event in due:
        new = applied(before, [event]).blocked & ~before.blocked
        if event.appear and new.any():
            alone = OccupancyGrid(new, before.resolution, before.origin)
            pose = state[None, [0, 1, 3]]
            d_new = WholeBodyDistance(robot, alone).distance(pose, controller.arm_q).distance[0]
            if d_new < needed:
                out.append(event)
    return out


def _measure(run: Run, robot, periods, inside_braking, vehicle, dt, arm_moves=False) -> None:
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
            robot,
            grid,
            states,
            run.controls[rows],
            arm,
            vehicle,
            dt,
            per_step=True,
            arm_moves=arm_moves,
        )
        along[rows] = np.minimum(along[rows], d)
    run.clearance_m = at_steps
    run.motion_clearance_m = along
    run.contact_unavoidable = np.zeros(len(run.times), dtype=bool)
    touching = np.flatnonzero(along < 0)
    if len(touching) and inside_braking:
        vanished = [dataclasses.replace(e, appear=False) for e in inside_braking]
        for (first, grid), last in zip(periods, ends, strict=True):
            rows = touching[(touching >= first) & (touching <= last)]
            if len(rows) == 0:
                continue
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
                    arm_moves=arm_moves,
                )
                run.contact_unavoidable[k] = d.min() >= 0
