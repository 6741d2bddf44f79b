"""`npfield-wb plan`: plan and simulate a run with the MPC, and write it."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from npfield_wb.cli.common import (
    add_json,
    config_changes,
    config_from_args,
    config_option,
    emit,
    field_default,
    floats,
    load_map_arg,
    seed,
)
from npfield_wb.errors import NPFieldError

NAME = "plan"
HELP = "plan and simulate a run with the MPC"


def add(sub) -> None:
    from npfield_wb.mpc.provider_factory import PROVIDERS
    from npfield_wb.mpc.solver import MPCConfig
    from npfield_wb.sim.closed_loop import LoopConfig

    p = sub.add_parser(NAME, help=HELP)
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--map", type=Path, help="map file")
    where.add_argument("--generated", type=seed, help="seed of a generated scenario")
    p.add_argument("--resolution", type=float, help="m per cell for .map/.npy (default 0.1)")
    p.add_argument(
        "--closed-edge",
        action="store_true",
        help="beyond the map's edge is an obstacle, as in a Nav2 costmap (a frame of occupied "
        "cells around the map); default: free space",
    )
    p.add_argument("--start", help="x,y,theta (world frame); default: the scenario's")
    p.add_argument(
        "--goal",
        help="x,y,theta; default: the scenario's (a run ends within --goal-tolerance of x,y "
        "and, with the SE(2) planner, of theta; with Theta*, whose path has no headings, the "
        "reference's heading follows the path)",
    )
    arm = p.add_mutually_exclusive_group()
    arm.add_argument("--arm", default="folded", help="folded | outstretched | side (folded)")
    arm.add_argument(
        "--arm-schedule",
        type=Path,
        help="CSV t,q1,...,q6 (t in seconds from 0): the arm changes at each row's time",
    )
    arm.add_argument(
        "--arm-trajectory",
        type=Path,
        help="CSV t,q1,...,q6: the arm moves while the base drives, interpolated in joint "
        "space between the rows",
    )
    arm.add_argument("--q", help="the carried arm configuration q1,...,q6 (radians)")
    p.add_argument(
        "--allow-stow",
        action="store_true",
        help="let the SE(2) planner stow the arm (base standing) where the carried "
        "configuration does not fit, and take it back after",
    )
    stow = p.add_mutually_exclusive_group()
    stow.add_argument("--stow", help="preset to stow the arm in (default: folded)")
    stow.add_argument("--stow-q", help="configuration q1,...,q6 to stow the arm in (radians)")
    from npfield_wb.planning.arm_motion import ArmMotionConfig

    config_option(p, ArmMotionConfig, "joint_speed_rad_s", "--joint-speed")
    p.add_argument("--model", type=Path, help="NPField checkpoint (default: the shipped model)")
    p.add_argument(
        "--potential",
        choices=PROVIDERS,
        default=PROVIDERS[0],
        help="obstacle term: the NPField model, the exact grid potential, or none",
    )
    config_option(p, MPCConfig, "model", "--vehicle")
    p.add_argument(
        "--no-compile",
        action="store_true",
        help="run the solver's functions in CasADi's virtual machine (no C compiler needed)",
    )
    p.add_argument(
        "--no-safety-filter",
        action="store_true",
        help="send plans unchecked (no exact whole-body check of the next states)",
    )
    config_option(p, LoopConfig, "speed")
    config_option(
        p,
        LoopConfig,
        "time_limit_s",
        "--time-limit",
        text="simulated seconds (raised to time_factor x the reference's travel time where "
        "that is longer)",
    )
    p.add_argument(
        "--goal-tolerance",
        metavar="METRES[,RADIANS]",
        help="the goal is reached within this distance and, with the SE(2) planner, this "
        f"heading (default {field_default(LoopConfig, 'goal_tolerance_m')},"
        f"{field_default(LoopConfig, 'goal_tolerance_rad')})",
    )
    config_option(p, LoopConfig, "replan_period_s", "--replan-period")
    p.add_argument(
        "--map-events",
        type=Path,
        help="CSV t,appear,x0,y0,x1,y1: boxes of cells that appear (1) or vanish (0) at "
        "t seconds of the run",
    )
    config_option(
        p,
        MPCConfig,
        "budget_s",
        "--step-budget",
        kind=float,
        text="wall-clock seconds a solve may take before the step falls back, for "
        "real-time use (None: the step is bounded by its iterations, so a simulated run "
        "does not depend on machine load)",
    )
    from npfield_wb.planning.global_path import GLOBAL_PLANNERS, GlobalPathConfig

    config_option(
        p,
        GlobalPathConfig,
        "planner",
        "--global",
        text=f"global planner: {' | '.join(GLOBAL_PLANNERS)}",
    )
    config_option(
        p,
        GlobalPathConfig,
        "budget_s",
        "--planning-time",
        text="wall-clock seconds each SE(2) plan may search, its heuristics included, as "
        "Nav2 Smac's max_planning_time ('inf': bounded by its expansions alone)",
    )
    p.add_argument("--out", type=Path, default=Path("out/plan"), help="run directory")
    add_json(p)
    p.set_defaults(run=run)


def _problem(args):
    """`(grid, start (3,), goal (3,), map reference)` from `--generated` or `--map`."""
    from npfield_wb.sim.scenarios import generated_scenario

    if args.generated is not None:
        if args.resolution is not None:
            raise NPFieldError("--resolution goes with --map (a generated scenario has its own)")
        scenario = generated_scenario(args.generated)
        grid, start, goal = scenario.grid, scenario.start, scenario.goal
        map_ref = {"generated": args.generated, "name": grid.name}
    else:
        grid = load_map_arg(args.map, args.resolution)
        if args.start is None or args.goal is None:
            raise NPFieldError("--start and --goal are needed with --map")
        start = goal = None
        map_ref = {"file": str(args.map.resolve()), "resolution": grid.resolution}
    if args.closed_edge:
        grid = grid.closed(1)
        map_ref["closed_edge"] = True
    if args.start is not None:
        start = floats(args.start, "--start")
    if args.goal is not None:
        goal = floats(args.goal, "--goal")
    for name, value in (("--start", start), ("--goal", goal)):
        if len(value) != 3 or not np.all(np.isfinite(value)):
            raise NPFieldError(f"{name} must be three finite numbers x,y,theta")
    return grid, start, goal, map_ref


def _goal_tolerance(text: str | None) -> dict:
    """`LoopConfig` fields from `--goal-tolerance METRES[,RADIANS]` (none where unset)."""
    if text is None:
        return {}
    values = floats(text, "--goal-tolerance")
    if len(values) not in (1, 2):
        raise NPFieldError(f"--goal-tolerance takes metres, or metres,radians; got '{text}'")
    names = ("goal_tolerance_m", "goal_tolerance_rad")
    return dict(zip(names, (float(v) for v in values), strict=False))


def _schedule(args, robot):
    from npfield_wb.control.arm_schedule import (
        ArmSchedule,
        read_arm_schedule,
        validate_schedule,
    )
    from npfield_wb.errors import InputError
    from npfield_wb.footprint import ARM_PRESETS, preset

    for path, interpolate in ((args.arm_schedule, False), (args.arm_trajectory, True)):
        if path is not None:
            schedule = read_arm_schedule(path, interpolate)
            try:
                validate_schedule(robot, schedule)
            except InputError as exc:
                raise InputError(f"{path}: {exc}") from None
            return schedule
    if args.q is not None:
        return ArmSchedule.constant(robot.require_valid(floats(args.q, "--q")))
    if args.arm not in ARM_PRESETS:
        raise NPFieldError(f"unknown arm pose '{args.arm}' (known: {', '.join(ARM_PRESETS)})")
    return ArmSchedule.constant(preset(args.arm))


def _stow(args):
    """The stowing settings of `--allow-stow`, `--stow`/`--stow-q` and `--joint-speed`, or None."""
    from npfield_wb.footprint import preset
    from npfield_wb.planning.arm_modes import StowConfig
    from npfield_wb.planning.arm_motion import ArmMotionConfig

    if not args.allow_stow:
        motion_set = config_changes(args, ArmMotionConfig)
        if args.stow is not None or args.stow_q is not None or motion_set:
            raise NPFieldError("--stow, --stow-q and --joint-speed go with --allow-stow")
        return None
    if args.stow_q is not None:
        stow = floats(args.stow_q, "--stow-q")
    else:
        stow = preset(args.stow or "folded")
    motion = config_from_args(args, ArmMotionConfig)
    return StowConfig(stow=tuple(float(v) for v in stow), motion=motion)


def run(args) -> None:
    from npfield_wb.footprint import WholeBodyRobot
    from npfield_wb.mpc.provider_factory import make_provider
    from npfield_wb.mpc.solver import MPCConfig
    from npfield_wb.planning.global_path import GlobalPathConfig
    from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
    from npfield_wb.viz.run_outputs import write_run_outputs

    robot = WholeBodyRobot()
    grid, start, goal, map_ref = _problem(args)
    schedule = _schedule(args, robot)
    loop = config_from_args(
        args,
        LoopConfig,
        global_path=config_from_args(args, GlobalPathConfig, stow=_stow(args)),
        **_goal_tolerance(args.goal_tolerance),
    )
    if args.no_safety_filter:
        loop = dataclasses.replace(loop, safety_filter=None)
    mpc_config = config_from_args(args, MPCConfig, compile=not args.no_compile)
    if loop.speed > mpc_config.v_max:
        raise NPFieldError(
            f"--speed {loop.speed} m/s exceeds the vehicle's top speed, {mpc_config.v_max} m/s"
        )
    if args.model is not None and args.potential != "npfield":
        raise NPFieldError("--model goes with --potential npfield")
    configurations = schedule.provider_configurations
    if schedule.moving and loop.global_path.stow is not None:
        raise NPFieldError("--allow-stow needs one carried arm, not --arm-trajectory")
    if loop.global_path.stow is not None:
        configurations = np.vstack([configurations, loop.global_path.stow.stow])
    from npfield_wb.sim.map_events import read_map_events

    events = read_map_events(args.map_events) if args.map_events is not None else ()
    provider = make_provider(args.potential, robot, grid, configurations, args.model)
    run = run_closed_loop(
        grid, robot, provider, start, goal, schedule, mpc_config, loop, map_events=events
    )
    meta = {
        "map": map_ref,
        "start": list(map(float, start)),
        "goal": list(map(float, goal)),
        "potential": args.potential,
        "model": str(provider.npfield.path) if args.potential == "npfield" else None,
        "mpc": dataclasses.asdict(mpc_config),
        "loop": dataclasses.asdict(loop),
        "map_events": [dataclasses.asdict(e) for e in events],
    }
    meta = json.loads(json.dumps(meta, default=list))
    arm = (
        args.arm_schedule
        or args.arm_trajectory
        or ("q=" + args.q if args.q is not None else args.arm)
    )
    stowing = ", stowing allowed" if args.allow_stow else ""
    title = f"{grid.name or 'map'}, {args.potential} potential, {arm} arm{stowing}"
    written = write_run_outputs(args.out, run, meta, robot, grid, title)
    result = {**run.metrics(), **written}
    clearance = result["min_clearance_m"]
    clearance = "n/a" if clearance is None else f"{clearance:.3f} m"
    if result["step_ms_median"] is None:
        # Start within the goal tolerance: the run ends before its first step.
        human = f"already at the goal, min clearance {clearance}"
    else:
        human = (
            f"{'reached the goal' if result['success'] else 'did not reach the goal'} in "
            f"{result['time_s']:.1f} s, min clearance {clearance}, "
            f"median step {result['step_ms_median']:.1f} ms"
        )
    emit(result, args.json, f"{human}; run written to {args.out}")
