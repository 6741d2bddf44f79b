"""Timing of the SE(2) global planner on generated problems: pose tables and search."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from npfield_wb.footprint.arm_poses import preset
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.planning.arm_modes import ArmModes
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.planning.hybrid_astar import HybridAStar
from npfield_wb.planning.se2_collision import FootprintCollisionChecker
from npfield_wb.planning.search_config import HybridAStarConfig
from npfield_wb.sim.scenarios import generated_scenario


def bench_global(
    robot: WholeBodyRobot,
    scenarios: int = 10,
    first_seed: int = 0,
    arms: tuple[str, ...] = ("folded", "outstretched", "side"),
    budget_s: float = 10.0,
    config: HybridAStarConfig | None = None,
    progress: Callable[[int], None] | None = None,
    stow: bool = False,
) -> dict:
    """Plan each generated problem (14 m at 10 cm) for each arm preset, from scratch.

    Returns per run the pose-table build (`table_s`), the search (`search_s`, its estimates
    included), its outcome, expansions, expansions a second and exact (Coal) calls, and the
    exact clearance of the found path's poses; medians and 95th percentiles over all runs,
    the table time given apart, and the median expansions a second over the runs that
    expanded at least 100 nodes (`expansions_per_s`: shorter ones time their estimates
    more than their search). `stow`: the arm
    preset is carried with stowing allowed (`planning.arm_modes`, the folded arm); the
    stowed pose's table counts in `table_s`, and each run says how many arm motions its path
    makes.
    """
    config = config or GlobalPathConfig().hybrid_astar  # what the closed loop plans with
    runs = []
    for k in range(scenarios):
        problem = generated_scenario(first_seed + k)
        for arm in arms:
            began = time.perf_counter()
            checker = FootprintCollisionChecker(robot, problem.grid, preset(arm))
            modes = None
            if stow:
                modes = ArmModes(robot, problem.grid, preset(arm), carried_checker=checker)
            table_s = time.perf_counter() - began
            search = HybridAStar(checker, config, modes)
            path = search.plan(problem.start, problem.goal, budget_s)
            runs.append(
                {
                    "seed": first_seed + k,
                    "arm": arm,
                    "outcome": path.outcome,
                    "table_s": table_s,
                    "search_s": path.planning_s,
                    "expansions": path.expansions,
                    "expansions_per_s": path.expansions / max(path.planning_s, 1e-9),
                    "exact_calls": checker.exact_calls,
                    "cusps": path.cusps if path.found else None,
                    "reconfigurations": len(path.reconfigurations),
                    "min_clearance_m": (
                        float(checker.clearance(path.poses).min()) if path.found else None
                    ),
                }
            )
            if progress is not None:
                progress(1)
    search = np.array([r["search_s"] for r in runs])
    table = np.array([r["table_s"] for r in runs])
    rates = [r["expansions_per_s"] for r in runs if r["expansions"] >= 100]
    return {
        "runs": runs,
        "problems": len(runs),
        "found": sum(r["outcome"] == "found" for r in runs),
        "search_s_median": float(np.median(search)),
        "search_s_p95": float(np.percentile(search, 95)),
        "table_s_median": float(np.median(table)),
        "table_s_p95": float(np.percentile(table, 95)),
        "expansions_per_s": float(np.median(rates)) if rates else None,
        "budget_s": budget_s,
        "stow": stow,
    }
