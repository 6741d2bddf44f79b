"""The MPC study and the planning benchmark, in their smallest form: records, resume, report."""

import json
from dataclasses import replace

import numpy as np
import pytest

from npfield_wb import InputError
from npfield_wb.bench.mpc_study import MPCStudyConfig, run_study
from npfield_wb.bench.planning import PlanningBenchConfig, run_benchmark
from npfield_wb.bench.planning_report import markdown_table
from npfield_wb.bench.records import RUNS_FILE
from npfield_wb.bench.sampling_planners import densify
from npfield_wb.bench.table_timing import bench_tables


def test_mpc_study_records_runs_and_resumes(tmp_path):
    config = MPCStudyConfig(
        scenarios=1, first_seed=3, arms=("folded",), providers=("grid",), time_limit_s=20
    )
    summary = run_study(config, tmp_path)
    grid = summary["providers"]["grid"]
    assert grid["runs"] == 1 and grid["planned_folded_driven_outstretched"]["runs"] == 1
    assert summary["grid"]["step_ms_median"] > 0 and grid["step_ms_p95"] >= grid["step_ms_median"]
    lines = (tmp_path / RUNS_FILE).read_text().splitlines()
    assert len(lines) == 2
    # A second call finds both runs on disk and runs nothing again.
    again = run_study(config, tmp_path)
    assert (tmp_path / RUNS_FILE).read_text().splitlines() == lines
    assert again["providers"]["grid"]["success_rate"] == grid["success_rate"]
    # Before, a resumed folder kept its records and the summary claimed the new setting.
    with pytest.raises(InputError, match=r"max_iter 2 \(now 3\); use a new folder"):
        run_study(replace(config, max_iter=3), tmp_path)
    assert (tmp_path / RUNS_FILE).read_text().splitlines() == lines
    more = run_study(replace(config, arms=("folded", "side")), tmp_path)  # chooses runs only
    assert more["providers"]["grid"]["runs"] == 2
    with pytest.raises(InputError, match="unknown arm"):
        MPCStudyConfig(arms=("waving",))
    with pytest.raises(InputError, match="at least one scenario, arm and provider"):
        MPCStudyConfig(arms=())


def test_planning_benchmark_writes_the_table(tmp_path):
    config = PlanningBenchConfig(
        scenarios=1,
        first_seed=3,
        arm_cases=("folded",),
        planners=("grid_mpc", "rrt_simplified"),
        sampling_checks=8_000,
        time_limit_s=30,
    )
    summary = run_benchmark(config, tmp_path)
    for name in ("grid_mpc", "rrt_simplified"):
        entry = summary["planners"][name]
        for key in ("success_rate", "collisions", "time_s_median", "length_m_mean"):
            assert key in entry
    table = (tmp_path / "table.md").read_text()
    assert table.startswith(markdown_table(summary)) and "| grid_mpc |" in table
    assert "Per arm case" in table and "| folded | grid_mpc | " in table
    saved = [json.loads(line) for line in (tmp_path / RUNS_FILE).read_text().splitlines()]
    assert {r["planner"] for r in saved} == {"grid_mpc", "rrt_simplified"}
    # A solved problem is collision-free by the exact distance along its path.
    for r in saved:
        if r["success"]:
            assert r["safety_m"] > 0 and not r["collision"]
            # The manoeuvres of each run with poses, counted from them.
            assert isinstance(r["cusps"], int) and isinstance(r["turns_in_place"], int)
    solved = [r for r in saved if r["planner"] == "grid_mpc" and r["success"]]
    if solved:
        mean = summary["planners"]["grid_mpc"]["cusps_mean"]
        assert mean == pytest.approx(sum(r["cusps"] for r in solved) / len(solved))
    assert (tmp_path / "paths_0.png").exists() and (tmp_path / "safety.png").exists()


def test_table_bench_counts_the_values_of_each_resolution(robot):
    result = bench_tables(robot, (0.1, 0.05), size_m=4.0, headings=8)
    cells = {r["resolution_m"]: r["cells"] for r in result["rows"]}
    # A 4 m map with 3 cells of padding at each edge: 46^2 cells at 0.1 m, 86^2 at 0.05 m.
    assert cells == {0.1: 8 * 46 * 46, 0.05: 8 * 86 * 86}
    assert [r["arm"] for r in result["rows"]] == ["folded", "outstretched", "side"] * 2
    assert result["by_resolution"]["0.05"]["cells"] == 8 * 86 * 86
    with pytest.raises(InputError, match="no coarser than"):
        bench_tables(robot, (0.1, 0.2), size_m=4.0, headings=8)


def test_densify_bounds_every_step():
    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, 3.0]])
    dense = densify(poses, 0.05, 0.05)
    steps = np.diff(dense, axis=0)
    assert np.all(np.linalg.norm(steps[:, :2], axis=1) <= 0.05 + 1e-12)
    assert np.all(np.abs(steps[:, 2]) <= 0.05 + 1e-12)
    np.testing.assert_allclose(dense[-1], poses[-1])


def test_real_map_crops_are_the_same_in_every_process(tmp_path):
    import os
    import subprocess
    import sys

    from npfield_wb.maps.generate import MapGeneratorConfig, generate_map
    from npfield_wb.maps.load import save_numpy_map

    path = save_numpy_map(
        generate_map(5, MapGeneratorConfig(kind="city", size_m=(30.0, 30.0))), tmp_path / "m.npz"
    )
    code = (
        "from npfield_wb.bench.planning import PlanningBenchConfig, benchmark_problems;"
        f"p = benchmark_problems(PlanningBenchConfig(scenarios=0, maps=({str(path)!r},)))[0];"
        "print(p.grid.origin, p.start.tolist())"
    )
    outputs = {
        subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env={**os.environ, "PYTHONHASHSEED": seed},
            check=True,
        ).stdout
        for seed in ("1", "2")
    }
    assert len(outputs) == 1


def test_ablations_name_their_rows():
    base = ("npfield_mpc", "grid_mpc", "rrt")
    assert PlanningBenchConfig(planners=base).all_planners == base
    unfiltered = PlanningBenchConfig(planners=base, ablation="unfiltered").all_planners
    assert unfiltered == base + ("npfield_mpc_unfiltered", "grid_mpc_unfiltered")
    integral = PlanningBenchConfig(planners=base, ablation="integral").all_planners
    assert integral == base + ("grid_mpc_integral",)
    # The 2 cm row is compared with the 10 cm grid MPC run as it is, without the filter.
    resolution = PlanningBenchConfig(planners=base, ablation="resolution").all_planners
    assert resolution == base + ("grid_mpc_unfiltered", "grid_mpc_2cm")
    with pytest.raises(InputError, match="unknown ablation"):
        PlanningBenchConfig(ablation="w3")


def test_global_planner_bench_reports_tables_apart_from_the_search():
    from npfield_wb.bench.global_timing import bench_global
    from npfield_wb.footprint import WholeBodyRobot

    result = bench_global(WholeBodyRobot(), scenarios=1, first_seed=3, arms=("folded",))
    assert result["problems"] == 1 and result["found"] == 1
    (run,) = result["runs"]
    assert run["outcome"] == "found" and run["min_clearance_m"] >= 0.05
    assert run["table_s"] > 0 and run["search_s"] > 0
    assert {"search_s_median", "search_s_p95", "table_s_median"} <= result.keys()


def test_a_touch_between_control_steps_and_on_an_unreached_run_is_counted(robot):
    # The side arm turns 0.8 rad in place between two control steps; a post lies on the arc
    # the arm sweeps, clear of both steps' poses.
    from npfield_wb.bench.planning_runs import evaluate_result
    from npfield_wb.control.arm_schedule import ArmSchedule
    from npfield_wb.footprint import preset
    from npfield_wb.maps import OccupancyGrid
    from npfield_wb.mpc.dynamics import DiffDrive, simulate
    from npfield_wb.potential.whole_body_distance import WholeBodyDistance
    from npfield_wb.sim.clearance import motion_clearance
    from npfield_wb.sim.scenarios import Scenario

    occ = np.zeros((60, 60), dtype=bool)
    base = np.array([3.05, 3.05])
    post = base + 0.9 * np.array([np.cos(np.radians(90)), np.sin(np.radians(90))])
    occ[int(post[1] / 0.1), int(post[0] / 0.1)] = True
    grid = OccupancyGrid(occ, 0.1)
    q = preset("side")
    controls = np.array([[0.0, 8.0], [0.0, 0.0]])  # 0.8 rad in one 0.1 s step
    states = simulate(DiffDrive(), np.array([*base, 0.0, 0.0]), controls[:1], 0.1)
    arm = np.tile(q, (2, 1))
    at_steps = WholeBodyDistance(robot, grid).along(states[:, [0, 1, 3]], arm).distance
    assert at_steps.min() > 0.1  # the sampled steps alone see no touch
    along = motion_clearance(robot, grid, states, controls, arm, DiffDrive(), 0.1)
    assert along.min() < 0
    problem = Scenario(grid, states[0, [0, 1, 3]], np.array([5.0, 5.0, 0.0]), "post")
    result = {"reached": False, "poses": states[:, [0, 1, 3]], "clearance": along}
    record = evaluate_result(result, problem, robot, ArmSchedule.constant(q))
    assert record["collision"] and not record["success"]


def test_the_stowing_case_counts_the_problems_that_need_it(tmp_path):
    # Generated problem 9: no passage to the goal admits the arm held to the side, the folded
    # arm passes (a 6,000-expansion search each decides, as the 36,000 one does in the full
    # benchmark).
    config = PlanningBenchConfig(
        scenarios=1,
        first_seed=9,
        arm_cases=("side_stow",),
        planners=("hybrid_astar",),
        se2_expansions=6_000,
        solvable_expansions=6_000,
    )
    summary = run_benchmark(config, tmp_path)
    entry = summary["stowing"]["side_stow"]["hybrid_astar"]
    assert entry["runs"] == 1 and entry["needs_stow"] == 1
    assert entry["reached"] == 1 and entry["collisions"] == 0
    assert entry["reconfigurations_median"] == 2
    (record,) = [
        json.loads(line)
        for line in (tmp_path / RUNS_FILE).read_text().splitlines()
        if json.loads(line)["planner"] == "hybrid_astar"
    ]
    # Measured with the arm each leg has and along each arm motion, by Coal.
    assert record["success"] and record["safety_m"] >= 0.05
    assert "Stowing allowed" in (tmp_path / "table.md").read_text()
