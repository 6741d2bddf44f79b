"""The embedded demo: everything it needs is shipped or generated, nothing is downloaded."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.generate import MapGeneratorConfig, generate_map
from npfield_wb.maps.sdf import sample_free_near_obstacles
from npfield_wb.mpc.grid_provider import GridPotentialProvider
from npfield_wb.mpc.npfield_provider import NPFieldProvider
from npfield_wb.mpc.solver import MPCConfig
from npfield_wb.planning.arm_modes import StowConfig
from npfield_wb.planning.global_path import GLOBAL_PLANNERS, GlobalPathConfig
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.scenarios import generated_scenario
from npfield_wb.viz.figures import plot_footprint, plot_potential_comparison
from npfield_wb.viz.run_outputs import write_run_outputs
from npfield_wb.viz.run_view import export_html

DEMO_SCENARIO = 3
"""Generated scenario the demo plans on."""
PASSAGE_SCENARIO = 0
"""Generated scenario of the global planners' comparison: a door in a wall that the robot, its
arm held to the side from 4 s on, passes only at the headings an SE(2) path plans."""
STOW_SCENARIO = 9
"""Generated scenario of the stow-to-pass run: the folded arm passes straight on; the arm held
to the side has only a long way round, which the SE(2) search finds after 14,380 expansions
(docs/benchmarks.md), more than `STOW_EXPANSIONS`."""
STOW_EXPANSIONS = 6000
"""The stow-to-pass run's SE(2) budget in expansions, not seconds, so that whether it stows
does not depend on the machine's speed."""


def run_demo(out: Path, seed: int = 0, model: Path | None = None) -> dict:
    """Write footprint pictures, learned-vs-exact potential fields on a generated map, a
    planned run (NPField MPC, the arm changing pose midway) with its pictures and 3D page, and
    the two global planners' runs through a passage (`compare_global_planners`), and a run
    that stows the arm to pass (`stow_to_pass`).

    Args:
        out: folder for the pictures and `summary.json`.
        seed: seed of the map and of the random arm configurations.
        model: NPField checkpoint (default: the shipped one).

    Returns:
        The summary (also written to `out/summary.json`).
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    robot = WholeBodyRobot()
    poses = {name: preset(name) for name in ARM_PRESETS}
    for k, q in enumerate(sample_arm_configurations(robot, 3, seed)):
        poses[f"random_{k}"] = q
    summary = {"out": str(out), "footprints": {}, "potential_fields": {}}
    for name, q in poses.items():
        footprint = robot.footprint(q)
        picture = plot_footprint(
            footprint, out / f"footprint_{name}.png", title=f"arm pose: {name}"
        )
        summary["footprints"][name] = {
            "q": [round(float(v), 6) for v in q],
            "area_m2": footprint.area_m2,
            "bbox_m": footprint.bbox.tolist(),
            "png": str(picture),
        }

    npfield = NPField(model)
    grid = generate_map(seed, MapGeneratorConfig(kind="corridors"))
    labeller = WholeBodyDistance(robot, grid)
    # A window centred on a free cell close to walls, where the potential has structure.
    rng = np.random.default_rng(seed)
    centre = sample_free_near_obstacles(grid, 1, rng, within_m=0.8, beyond_m=0.4)[0]
    for name in ("folded", "outstretched"):
        q = poses[name]
        image = npfield.footprint_image(robot.footprint(q))
        picture = plot_potential_comparison(
            npfield,
            labeller,
            grid,
            q,
            image,
            centre,
            out / f"potential_{name}.png",
            title=f"{name} arm, heading 0 deg, map {grid.name}",
        )
        summary["potential_fields"][name] = str(picture)
    summary["run"] = plan_demo_run(out / "run", robot, npfield)
    summary["global_planners"] = compare_global_planners(out / "global_planners", robot)
    summary["stow_to_pass"] = stow_to_pass(out / "stow_to_pass", robot, npfield)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def plan_demo_run(out: Path, robot: WholeBodyRobot, npfield: NPField) -> dict:
    """Plan the demo scenario with the arm folded, then outstretched from 4 s on; write the run,
    its plot, the clearance report and the Meshcat page (`scene.html`)."""
    scenario = generated_scenario(DEMO_SCENARIO)
    schedule = ArmSchedule(
        np.array([0.0, 4.0]), np.array([preset("folded"), preset("outstretched")])
    )
    provider = NPFieldProvider(npfield, robot)
    mpc_config = MPCConfig(compile=True)
    run = run_closed_loop(
        scenario.grid, robot, provider, scenario.start, scenario.goal, schedule, mpc_config
    )
    meta = {
        "map": {"generated": DEMO_SCENARIO, "name": scenario.grid.name},
        "start": scenario.start.tolist(),
        "goal": scenario.goal.tolist(),
        "potential": "npfield",
        "model": str(npfield.path),
        "arm_schedule": {"t": schedule.times.tolist(), "q": schedule.configurations.tolist()},
    }
    written = write_run_outputs(
        out, run, meta, robot, scenario.grid, f"{scenario.name}: folded, outstretched from 4 s"
    )
    html = export_html(out, out / "scene.html", robot)
    return {**run.metrics(), **written, "html": str(html)}


def compare_global_planners(out: Path, robot: WholeBodyRobot) -> dict:
    """Drive `PASSAGE_SCENARIO` (arm folded, then to the side from 4 s) with the exact grid
    potential, once on Theta*'s path and once on the SE(2) planner's; write each run's files
    under `out/<planner>` and return their metrics."""
    schedule = ArmSchedule(np.array([0.0, 4.0]), np.array([preset("folded"), preset("side")]))
    footprints = [robot.footprint(q) for q in schedule.configurations]
    scenario = generated_scenario(PASSAGE_SCENARIO, footprints=footprints)
    provider = GridPotentialProvider(robot, scenario.grid, schedule.configurations)
    results = {}
    for planner in GLOBAL_PLANNERS:
        loop = LoopConfig(time_limit_s=40.0, global_path=GlobalPathConfig(planner=planner))
        run = run_closed_loop(
            scenario.grid,
            robot,
            provider,
            scenario.start,
            scenario.goal,
            schedule,
            MPCConfig(compile=True),
            loop,
        )
        meta = {
            "map": {"generated": PASSAGE_SCENARIO, "name": scenario.grid.name},
            "start": scenario.start.tolist(),
            "goal": scenario.goal.tolist(),
            "potential": "grid",
            "global_planner": planner,
            "arm_schedule": {"t": schedule.times.tolist(), "q": schedule.configurations.tolist()},
        }
        title = f"{scenario.name}, side arm from 4 s: {planner} + grid MPC ({run.outcome})"
        written = write_run_outputs(out / planner, run, meta, robot, scenario.grid, title)
        results[planner] = {**run.metrics(), **written}
    return results


def stow_to_pass(out: Path, robot: WholeBodyRobot, npfield: NPField) -> dict:
    """Drive `STOW_SCENARIO` carrying the arm to the side, with the NPField MPC and stowing
    allowed, each plan bounded by `STOW_EXPANSIONS`: the carried pose finds no way within it,
    so the planner folds the arm in front of the passage and unfolds it after. Writes
    the run, its plot (the reconfigurations marked) and its Meshcat page, and returns its
    metrics and reconfigurations."""
    carried = preset("side")
    footprints = [robot.footprint(q) for q in (carried, preset("folded"))]
    scenario = generated_scenario(STOW_SCENARIO, footprints=footprints)
    loop = LoopConfig(global_path=GlobalPathConfig(stow=StowConfig()).with_budget(STOW_EXPANSIONS))
    run = run_closed_loop(
        scenario.grid,
        robot,
        NPFieldProvider(npfield, robot),
        scenario.start,
        scenario.goal,
        ArmSchedule.constant(carried),
        MPCConfig(compile=True),
        loop,
    )
    meta = {
        "map": {"generated": STOW_SCENARIO, "name": scenario.grid.name},
        "start": scenario.start.tolist(),
        "goal": scenario.goal.tolist(),
        "potential": "npfield",
        "model": str(npfield.path),
        "carried": carried.tolist(),
        "stow": list(StowConfig().stow),
    }
    title = f"{scenario.name}: arm to the side, stowing allowed ({run.outcome})"
    written = write_run_outputs(out, run, meta, robot, scenario.grid, title)
    html = export_html(out, out / "scene.html", robot)
    return {
        **run.metrics(),
        **written,
        "html": str(html),
        "reconfigurations_list": run.reconfigurations,
    }
