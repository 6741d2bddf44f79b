"""One run of a planning-benchmark row (an MPC stack, the SE(2) planner alone) and the exact
evaluation of any row's result."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from npfield_wb.bench.sampling_planners import ExactChecker, densify
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.errors import NoPathError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.mpc.safety_filter import SafetyFilterConfig
from npfield_wb.mpc.solver import MPCConfig
from npfield_wb.planning.arm_modes import ArmModes, StowConfig
from npfield_wb.planning.arm_motion import ArmMotionConfig
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.planning.hybrid_astar import HybridAStar
from npfield_wb.planning.path_metrics import path_metrics, resample
from npfield_wb.planning.path_smoother import SmootherConfig, smooth_path
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.planning.swept_arm import SWEPT_STEP_M, swept_configurations
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.scenarios import Scenario

STOWING = StowConfig(motion=ArmMotionConfig(planner_budget_s=None, planner_checks=2000))
"""The benchmark's stowing: the joint-space planner bounded by 2,000 validity checks, not
0.3 s, so an arm motion does not depend on the machine's load (2,000 checks find the test's
two-pillar motion in about 0.5 s here)."""


def run_mpc(
    provider,
    problem: Scenario,
    robot: WholeBodyRobot,
    schedule: ArmSchedule,
    config,
    compile_solver: bool,
    safety_filter: bool = True,
    global_planner: str = "theta_star",
    stow: bool = False,
) -> dict:
    """Global planner + MPC closed loop; its time is the median MPC step (encoding + solve).

    The clearance is that of the executed motion, between steps included (`Run.motion_clearance_m`),
    and of each arm motion, measured by the loop along its joint path every 0.02 rad at the
    base pose where it was made (`stow`: the SE(2) planner may stow the arm).
    """
    try:
        run = run_closed_loop(
            problem.grid,
            robot,
            provider,
            problem.start,
            problem.goal,
            schedule,
            MPCConfig(compile=compile_solver),
            LoopConfig(
                speed=config.speed,
                time_limit_s=config.time_limit_s,
                safety_filter=SafetyFilterConfig() if safety_filter else None,
                global_path=GlobalPathConfig(
                    planner=global_planner, stow=STOWING if stow else None
                ).with_budget(config.se2_expansions, config.se2_budget_s),
            ),
        )
    except NoPathError as error:
        # No passage to the goal fits the footprint: the planner declines, as a sampling
        # planner that finds nothing does, after the time it spent looking.
        return {
            "reached": False,
            "time_s": None,
            "status": str(error),
            "outcome": "no_path",
            "global_time_s": error.planning_s,
        }
    return {
        "reached": bool(run.success),
        "time_s": float(np.median(run.step_ms) / 1e3) if len(run.step_ms) else None,
        "step_s_p95": float(np.percentile(run.step_ms, 95) / 1e3) if len(run.step_ms) else None,
        "provider": run.provider,
        "poses": run.states[:, [0, 1, 3]],
        "clearance": np.r_[
            run.motion_clearance_m,
            [r["min_clearance_m"] for r in run.reconfigurations],
        ],
        "outcome": run.outcome,
        "global_time_s": run.global_time_s,
        "recoveries": run.recoveries,
        "safety_stops": run.safety_stops,
        "tracking_plans": run.tracking_plans,
        "reconfigurations": len(run.reconfigurations),
        "reconfiguration_s": sum(r["duration_s"] for r in run.reconfigurations),
    }


def run_se2_search(
    problem: Scenario,
    robot: WholeBodyRobot,
    schedule: ArmSchedule,
    budget_s: float | None,
    stow: bool = False,
    max_expansions: int | None = None,
    smoother: SmootherConfig | None = None,
) -> dict:
    """The SE(2) planner alone on one problem, for every arm configuration of the schedule
    (`stow`: its one configuration carried, the arm stowed where that does not fit; the
    path is then measured leg by leg with the arm each leg has, and each arm motion along
    its joint path every 0.02 rad). Its time is the search's, the pose tables built before.
    It stops after `max_expansions` (default: the search's own) or `budget_s` seconds
    (None: no time limit). `smoother`: its path then goes through that smoother
    (`planning.path_smoother`), its time counted; None: the search's own path, as `plan`
    follows it by default."""
    tables = SearchTables()
    boxes = tables.boxes(problem.grid)
    if schedule.moving:
        qs = timeless_configurations(robot, schedule)
        checker = tables.search_checker(robot, problem.grid, qs, SWEPT_STEP_M)
    else:
        qs = np.unique(schedule.configurations, axis=0)
        checker = tables.search_checker(robot, problem.grid, qs)
    modes = None
    if stow:
        carried = schedule.configurations[0]
        modes = ArmModes(
            robot, problem.grid, carried, STOWING, carried_checker=checker, boxes=boxes
        )
    began = time.perf_counter()
    search = GlobalPathConfig().hybrid_astar
    if max_expansions is not None:
        search = replace(search, max_expansions=int(max_expansions))
    planner = HybridAStar(checker, search, modes)
    path = planner.plan(problem.start, problem.goal, budget_s)
    if path.found and smoother is not None:
        path = smooth_path(path, planner.checkers, smoother, search)
    elapsed = time.perf_counter() - began
    if not path.found:
        return {
            "reached": False,
            "time_s": elapsed,
            "outcome": "no_path",
            "global_time_s": elapsed,
            "expansions": path.expansions,
        }
    out = {
        "reached": True,
        "time_s": elapsed,
        "expansions": path.expansions,
        "poses": path.poses,
        "outcome": "reached",
        "global_time_s": elapsed,
        "reconfigurations": len(path.reconfigurations),
        "reconfiguration_s": sum(r.motion.duration_s for r in path.reconfigurations),
    }
    if stow:
        out["clearance"] = planned_clearance(robot, problem.grid, path, schedule.configurations[0])
    return out


def timeless_configurations(robot: WholeBodyRobot, schedule: ArmSchedule) -> np.ndarray:
    """`(K, 6)` the configurations a row without time (a geometric path) is checked with:
    every entry of a schedule; for an arm trajectory, every configuration it passes through
    (its swept footprint, `planning.swept_arm`, sampled every `SWEPT_STEP_M` of arm motion;
    the SE(2) search adds half of that to its margin)."""
    if schedule.moving:
        return swept_configurations(robot, schedule.configurations, SWEPT_STEP_M)
    return schedule.configurations


def planned_clearance(robot, grid, path, carried: np.ndarray) -> np.ndarray:
    """Exact distance along an SE(2) path with arm motions: each leg's poses every 2 cm /
    0.02 rad with its arm, and each arm motion every 0.02 rad at its pose."""
    exact = WholeBodyDistance(robot, grid)
    rcs = path.reconfigurations
    parts = []
    for k, rows in enumerate(path.legs()):
        q = carried if k == 0 else rcs[k - 1].motion.end
        parts.append(exact.distance(densify(path.poses[rows]), q).distance)
    for rc in rcs:
        parts.append(exact.moving(rc.pose, rc.motion.samples(0.02)))
    return np.concatenate(parts)


def evaluate_result(result: dict, problem: Scenario, robot, schedule: ArmSchedule) -> dict:
    """Success, collision, metrics and safety distance of a planner's result.

    Every result with poses is checked, reached or not: a run that touched and then stalled
    counts as a collision. A success is a reached goal with no touch.
    """
    reached = bool(result.get("reached"))
    outcome = result.get("outcome", "reached" if reached else "no_path")
    base = {
        "time_s": result.get("time_s"),
        "outcome": outcome,
        "global_time_s": result.get("global_time_s", result.get("time_s")),
    }
    if "reconfigurations" in result:
        base["reconfigurations"] = result["reconfigurations"]
        base["reconfiguration_s"] = float(result["reconfiguration_s"])
    for key in ("step_s_p95", "provider", "expansions", "safety_stops", "tracking_plans"):
        if key in result:
            base[key] = result[key]
    if "poses" not in result:
        return {"success": False, "collision": False, **base}
    poses = np.asarray(result["poses"])
    if "clearance" in result:
        # An executed run: its motion, measured with the arm it had.
        clearance = np.asarray(result["clearance"])
    else:
        checked = timeless_configurations(robot, schedule)
        clearance = ExactChecker(robot, problem.grid, checked).distance(densify(poses))
    safety = float(clearance.min())
    return {
        "success": reached and safety > 0,
        "collision": safety <= 0,
        "safety_m": safety,
        **base,
        **path_metrics(poses[:, :3]),
        "path": np.round(resample(poses[:, :2], 0.1), 3).tolist(),
    }
