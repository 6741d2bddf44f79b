"""The command line: JSON output and one-line errors with exit status 2."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from npfield_wb.footprint import preset


def run(*args):
    return subprocess.run(
        [sys.executable, "-m", "npfield_wb", *args], capture_output=True, text=True, timeout=120
    )


def test_footprint_json_has_the_documented_keys():
    result = run("footprint", "--pose", "outstretched", "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert {"area_m2", "bbox_m", "q", "polygon", "cells"} <= data.keys()
    assert len(data["q"]) == 6 and data["bbox_m"][2] > 1.0
    assert data["cells"] and all(len(c) == 2 for c in data["cells"])


def test_footprint_custom_q_and_png(tmp_path):
    png = tmp_path / "fp.png"
    result = run("footprint", "--q=1.5707963,0,0,0,0,0", "--png", str(png), "--json")
    assert result.returncode == 0, result.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert json.loads(result.stdout)["bbox_m"][2] > 1.2


@pytest.mark.parametrize(
    "args,needle",
    [
        (["footprint", "--q=1,2,3"], "expected 6"),
        (["footprint", "--q=0,0,0,nan,0,0"], "ur5_wrist_1_joint"),
        (["footprint", "--q=0,0,4,0,0,0"], "ur5_elbow_joint"),
        (["footprint", "--q=a,b"], "comma-separated"),
        (["footprint", "--pose", "handstand"], "unknown arm pose"),
        (["footprint", "--bogus"], "unrecognized arguments"),
        (["view", "no/such/run"], "not a run directory"),
        (["view", __file__], "not a run directory"),  # a file, not a folder
        (["plan", "--generated", "3", "--potential", "grid", "--model", "x.pt"], "--model goes"),
        (["bench", "planning", "--ablation", "w3"], "invalid choice"),
        (["bench", "mpc", "--arms", "waving"], "unknown arm pose"),
        (["bench", "tables", "--resolutions", "0.03", "--size", "4"], "divide them evenly"),
        (["bench", "tables", "--resolutions", "0.00001"], "M values, more than 100 M"),
        (["plan", "--generated", "-1"], "a seed is a non-negative integer, got '-1'"),
        (
            ["dataset", "generate", "--out", "/nonexistent/ds", "--seed", "-1"],
            "a seed is a non-negative integer",  # before: a worker's traceback
        ),
        # What a new user met (before: tracebacks, or nonsense taken without a word).
        (["bench", "soak", "--runs", "1.5"], "--runs: invalid int value"),
        (["bench", "labels", "--seed", "-1"], "a seed is a non-negative integer"),
        (["footprint", "--nav2", "--padding", "inf"], "a finite number >= 0 metres"),
        (["footprint", "--size", "100000000"], "cells per side is more than 8192"),
        (["footprint", "--q=1,,0,0,0,0,0"], "comma-separated numbers"),
        (["footprint", "--q=0,1.57,0,0,0,0"], "puts base_link into ur5_upper_arm_link"),
        (["bench", "tables", "--size", "nan"], "must be finite"),
        (["bench", "scene", "--size", "1e6"], "cells, more than 1e+08"),
        (
            ["dataset", "generate", "--out", "/nonexistent/ds", "--map-size", "nan"],
            "must be finite",
        ),
        (["bench", "planning", "--planners", ","], "an empty name"),
        (["bench", "mpc", "--providers", ","], "an empty name"),
        (["bench", "global", "--arms", ","], "--arms must be comma-separated names"),
        (
            ["bench", "mpc", "--providers", "grid", "--model", "x.pt"],
            "--model goes with the npfield",
        ),
        (["bench", "planning", "--planners", "grid_mpc", "--model", "x.pt"], "--model goes with"),
        # Refused before the work, not after it (before: 25 s of labels, then the error).
        (["bench", "labels", "--out", "/proc/x.json"], "/proc/x.json cannot be written"),
        (
            ["query", "--map", "m.map", "--poses", "p.csv", "--w1", "20"],
            "--w1, --w2 and --s go with --potential",
        ),
        (
            [
                "query",
                "--map",
                "m.map",
                "--poses",
                "p.csv",
                "--potential",
                "exact",
                "--out",
                "p.csv",
            ],
            "is the pose file itself",
        ),
        (["plan", "--generated", "3", "--resolution", "0.05"], "--resolution goes with --map"),
        (["plan", "--generated", "3", "--speed", "nan"], "must be positive numbers"),
        (["plan", "--generated", "3", "--speed", "3"], "exceeds the vehicle's top speed"),
        (["plan", "--generated", "3", "--planning-time", "0"], "budget_s must be a positive"),
        (["plan", "--generated", "3", "--goal-tolerance", "0.1,x"], "comma-separated"),
        (["plan", "--generated", "3", "--goal-tolerance", "0.1,0.2,0.3"], "metres,radians"),
        (["plan", "--generated", "3", "--goal-tolerance", "0.1,0"], "must be positive numbers"),
        (["footprint", "--max-height", "-1"], "max_height must be a positive"),
        (["footprint", "--resolution", "nan"], "positive resolution"),
        (["footprint", "--pose", "random", "--seed", "-1"], "non-negative integer"),
        (["footprint", "--png", "footprint.txt"], "a picture needs a file name ending in"),
        (["plan", "--generated", "3", "--q=0,0,3.1,0,0,0"], "puts ur5_shoulder_link into"),
        (["plan", "--generated", "3", "--q=0,0,0,0,0,9"], "ur5_wrist_3_joint = 9 rad"),
        (["plan", "--generated", "3", "--q=1,2"], "expected 6"),
        # A value starting with a minus sign is a value (before, "expected one argument").
        (["footprint", "--q", "-1,2,3"], "expected 6"),
        (["plan", "--generated", "3", "--start", "-40,2,0"], "start pose (-40, 2) lies off"),
        (["plan", "--generated", "3", "--stow", "folded"], "go with --allow-stow"),
        (["plan", "--generated", "3", "--allow-stow", "--stow", "juggling"], "unknown arm pose"),
        (
            ["plan", "--generated", "3", "--allow-stow", "--stow-q=0,0,3.1,0,0,0"],
            "puts ur5_shoulder_link into",
        ),
        (
            ["plan", "--generated", "3", "--allow-stow", "--global", "theta_star"],
            "needs the SE(2) planner",
        ),
        (
            ["plan", "--generated", "3", "--allow-stow", "--joint-speed", "0"],
            "must be positive numbers",
        ),
    ],
)
def test_user_errors_are_one_line_with_exit_2(args, needle):
    result = run(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert needle in lines[0]
    assert "Traceback" not in result.stderr
    assert result.stdout == ""


def test_unwritable_png_path_is_a_one_line_error(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    result = run("footprint", "--png", str(blocker / "fp.png"))
    assert result.returncode == 2
    assert len(result.stderr.strip().splitlines()) == 1
    assert "Traceback" not in result.stderr
    # Before: "[Errno 17] File exists: '.../a-file'".
    assert "a-file is a file, so" in result.stderr and "fp.png cannot be made" in result.stderr


def test_a_benchmark_with_no_problems_and_an_eval_with_no_near_poses_say_so(tmp_path):
    from npfield_wb.cli.evaluate import _summary

    empty = tmp_path / "no-maps"
    empty.mkdir()
    result = run(
        "bench", "planning", "--scenarios", "0", "--maps", str(empty), "--out", str(tmp_path / "b")
    )
    assert result.returncode == 2 and "no problems to run" in result.stderr
    assert "Traceback" not in result.stderr  # before: matplotlib's boxplot of nothing
    figures = {
        "collision_f1": 1.0,
        "false_alarm_rate": 0.0,
        "grad_cosine": None,  # no pose near an obstacle: before, a TypeError
        "rmse": 2.5,
        "arm_only_recall": None,
        "arm_only_contacts": 0,
    }
    assert "grad cos -, RMSE 2.50, arm-only recall - of 0" in _summary("unseen", figures)


def write_wall_map(path):
    # 40 x 40 cells at 0.1 m; a wall along the column at x in [3.0, 3.2].
    rows = ["." * 30 + "@@" + "." * 8 for _ in range(40)]
    path.write_text("type octile\nheight 40\nwidth 40\nmap\n" + "\n".join(rows) + "\n")
    return path


def test_plan_with_a_closed_edge_refuses_a_goal_whose_arm_reaches_past_the_edge(tmp_path, robot):
    from npfield_wb.footprint import preset
    from npfield_wb.maps import load_map
    from npfield_wb.planning.global_path import plan_global_path

    mapfile = write_wall_map(tmp_path / "w.map")
    # Facing -y, the outstretched arm reaches 1.24 m ahead: 0.64 m past the map's lower edge.
    start, goal = "1.0,2.0,0.0", "1.5,0.6,-1.5708"
    path = plan_global_path(
        load_map(mapfile, 0.1),
        robot,
        np.array([1.0, 2.0, 0.0]),
        np.array([1.5, 0.6, -1.5708]),
        preset("outstretched")[None],
    )
    assert path.se2 is not None and path.se2.outcome == "found"  # beyond an open edge: free
    args = ["plan", "--map", str(mapfile), "--start", start, "--goal", goal, "--out", str(tmp_path)]
    result = run(*args, "--arm", "outstretched", "--closed-edge")
    assert result.returncode == 2
    assert result.stderr.count("\n") == 1 and "the goal pose is not clear" in result.stderr


def test_map_info_json(tmp_path):
    result = run("map", "info", str(write_wall_map(tmp_path / "w.map")), "--json")
    assert result.returncode == 0, result.stderr
    info = json.loads(result.stdout)
    assert {
        k: info[k] for k in ("width", "height", "resolution", "occupied", "free", "unknown")
    } == {"width": 40, "height": 40, "resolution": 0.1, "occupied": 80, "free": 1520, "unknown": 0}


def test_malformed_map_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "bad.map"
    bad.write_text("type octile\nheight 2\nwidth 3\nmap\n...\n.\n")
    result = run("map", "info", str(bad))
    assert result.returncode == 2 and "bad.map" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_an_empty_numpy_map_is_a_one_line_error(tmp_path):
    empty = tmp_path / "empty.npy"
    empty.write_bytes(b"")
    result = run("map", "info", str(empty))
    assert result.returncode == 2 and "empty.npy: not a numpy file" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1 and "Traceback" not in result.stderr


def test_query_exact_and_grid(tmp_path):
    mapfile = write_wall_map(tmp_path / "w.map")
    poses = tmp_path / "poses.csv"
    # Folded robot facing the wall, its bumper (x + 0.4937) 0.3 m short of it; then rotated.
    poses.write_text(
        "x,y,theta,q1,q2,q3,q4,q5,q6\n"
        "2.2063,2.0,0.0,-1.5707963,0,-2.8,1.5707963,0,0\n"
        "1.0,2.0,1.5707963,1.5707963,0,0,0,0,0\n"
    )
    out = tmp_path / "out.csv"
    result = run(
        "query",
        "--map",
        str(mapfile),
        "--poses",
        str(poses),
        "--potential",
        "exact",
        "--out",
        str(out),
        "--json",
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert data["config"] == {
        "w1": 15.0,
        "w2": 10.0,
        "s": 0.1,
        "aggregation": "max",
        "resolution": 0.1,
        "window_size": 50,
        "footprint_raster": "overlap",
    }
    assert data["distance_m"][0] == pytest.approx(0.3, abs=1e-6)
    assert len(data["potential"]) == 2 and len(data["gradient"]) == 2
    assert data["gradient"][0][0] > 0  # moving towards the wall raises J
    lines = out.read_text().splitlines()
    assert lines[0].startswith("x,y,theta,q1,q2,q3,q4,q5,q6,distance_m,potential")
    assert len(lines) == 3
    grid = run(
        "query", "--map", str(mapfile), "--poses", str(poses), "--potential", "grid", "--json"
    )
    assert grid.returncode == 0, grid.stderr
    assert json.loads(grid.stdout)["distance_m"][0] == pytest.approx(0.3, abs=0.1)


@pytest.mark.parametrize(
    "row,needle",
    [
        ("1,2,0,0,0,0,0,0", "row 2 has 8 values"),
        ("1,2,0,0,0,abc,0,0,0", "row 2 has a value that is not a number"),
        ("1,2,nan,0,0,0,0,0,0", "row 2 has a non-finite theta"),
        ("1,2,0,0,0,9,0,0,0", "row 2: joint ur5_elbow_joint"),
    ],
)
def test_query_refuses_bad_rows_by_number(tmp_path, row, needle):
    mapfile = write_wall_map(tmp_path / "w.map")
    poses = tmp_path / "poses.csv"
    poses.write_text("x,y,theta,q1,q2,q3,q4,q5,q6\n1,1,0,0,0,0,0,0,0\n" + row + "\n")
    result = run("query", "--map", str(mapfile), "--poses", str(poses))
    assert result.returncode == 2
    assert needle in result.stderr and len(result.stderr.strip().splitlines()) == 1


def test_query_with_the_shipped_model(tmp_path):
    mapfile = write_wall_map(tmp_path / "w.map")
    poses = tmp_path / "poses.csv"
    poses.write_text(
        "x,y,theta,q1,q2,q3,q4,q5,q6\n"
        "2.7,2.0,0.0,-1.5707963,0,-2.8,1.5707963,0,0\n"  # bumper 0.2 m inside the wall
        "1.0,2.0,3.14159,-1.5707963,0,-2.8,1.5707963,0,0\n"  # 1.5 m clear of it, facing away
    )
    result = run("query", "--map", str(mapfile), "--poses", str(poses), "--json")
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert set(data) >= {"config", "potential", "gradient", "model"}
    assert len(data["gradient"]) == 2 and len(data["gradient"][0]) == 3
    assert data["potential"][0] > data["potential"][1]
    both = run(
        "query",
        "--map",
        str(mapfile),
        "--poses",
        str(poses),
        "--model",
        "x.pt",
        "--potential",
        "exact",
    )
    assert both.returncode == 2 and "either --potential or --model" in both.stderr


def test_eval_and_bench_model_report_their_keys(tmp_path):
    result = run("eval", "--poses", "20", "--unseen-arms", "1", "--json")
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    for part in ("seen_arms", "unseen_arms"):
        keys = {
            "rmse",
            "mae",
            "collision_f1",
            "collision_recall",
            "false_alarm_rate",
            "grad_cosine",
            "samples",
            "arm_only_contacts",
            "arm_only_recall",
        }
        assert keys <= report[part].keys()
        assert 0.0 <= report[part]["collision_f1"] <= 1.0
        assert report[part]["arm_only_contacts"] <= report[part]["positives"]
    bench = run("bench", "model", "--repeats", "5", "--no-compile", "--json")
    assert bench.returncode == 0, bench.stderr
    figures = json.loads(bench.stdout)
    assert {"encode_ms", "npfunction_us", "npfunction_grad_us"} <= figures.keys()
    stages = [k for k in figures if k.startswith("stage_")]
    assert len(stages) == 5 and all(figures[k] > 0 for k in stages)


def test_model_for_another_resolution_is_refused_by_the_cli(tmp_path):
    from npfield_wb.potential import PotentialConfig
    from npfield_wb.potential.checkpoint import save_checkpoint
    from npfield_wb.potential.model import NPFieldModel
    from npfield_wb.potential.model_config import ModelConfig

    config = ModelConfig(
        resolution=0.02,
        image_size=256,
        map_channels=(4, 4, 4),
        map_embedding=8,
        footprint_channels=(4, 4, 4),
        footprint_embedding=4,
    )
    path = save_checkpoint(
        tmp_path / "fine.pt", NPFieldModel(config), PotentialConfig(resolution=0.02)
    )
    mapfile = write_wall_map(tmp_path / "w.map")
    poses = tmp_path / "poses.csv"
    poses.write_text("x,y,theta,q1,q2,q3,q4,q5,q6\n1,1,0,0,0,0,0,0,0\n")
    broken = tmp_path / "broken.pt"
    broken.write_text("garbage")
    result = run("query", "--map", str(mapfile), "--poses", str(poses), "--model", str(broken))
    assert result.returncode == 2 and "not a readable checkpoint" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    # A 2 cm model answers on a 10 cm map by resampling windows; its own settings are reported.
    ok = run("query", "--map", str(mapfile), "--poses", str(poses), "--model", str(path), "--json")
    assert ok.returncode == 0, ok.stderr
    assert json.loads(ok.stdout)["config"]["resolution"] == 0.02


@pytest.mark.parametrize(
    "rows,needle",
    [
        ("0,0,1.5,0,0,0,0", "puts base_link into ur5_upper_arm_link"),  # arm through the base
        ("0,0,0,0,0,0,0\nnan,0,0,0,0,0,0", "row 2 has a non-finite t"),
        ("0,0,0,0,0,0,0\n2,0,0,0", "row 2 has 4 values, not 7"),
    ],
)
def test_bad_arm_schedules_are_named(tmp_path, rows, needle):
    schedule = tmp_path / "arm.csv"
    schedule.write_text("t,q1,q2,q3,q4,q5,q6\n" + rows + "\n")
    result = run(
        "plan", "--generated", "3", "--arm-schedule", str(schedule), "--out", str(tmp_path)
    )
    assert result.returncode == 2 and needle in result.stderr, result.stderr
    assert "Traceback" not in result.stderr


def test_binary_arm_schedule_is_not_a_traceback(tmp_path):
    schedule = tmp_path / "arm.csv"
    schedule.write_bytes(bytes(range(256)))
    result = run("plan", "--generated", "3", "--arm-schedule", str(schedule))
    assert result.returncode == 2 and "not a text file" in result.stderr, result.stderr


def test_plan_from_the_goal_reports_it_is_already_there(tmp_path):
    from npfield_wb.sim.scenarios import generated_scenario

    start = ",".join(str(v) for v in generated_scenario(3).start)
    result = run(
        "plan", "--generated", "3", "--goal", start, "--potential", "none", "--out", str(tmp_path)
    )
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("already at the goal")


def test_plan_reaches_the_goals_heading_to_the_tolerance_given(tmp_path):
    from npfield_wb.se2 import wrap_angle
    from npfield_wb.sim.scenarios import generated_scenario

    goal = np.array([*generated_scenario(3).goal[:2], 0.5])
    result = run(
        "plan", "--generated", "3", "--goal", ",".join(str(v) for v in goal),
        "--goal-tolerance", "0.1,0.05", "--potential", "none", "--json", "--out", str(tmp_path),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["success"]
    end = np.loadtxt(tmp_path / "trajectory.csv", delimiter=",", skiprows=1)[-1, 1:4]
    assert np.hypot(*(end[:2] - goal[:2])) <= 0.1
    # Within the 0.05 rad given, not only the default 0.15.
    assert abs(wrap_angle(end[2] - goal[2])) <= 0.05


def test_quick_planning_benchmark_produces_the_table(quick_planning_bench):
    # What CI runs of the planning benchmark: a few problems, every planner, the report.
    tmp_path, summary = quick_planning_bench
    planners = summary["planners"]
    expected = {"npfield_mpc", "grid_mpc", "npfield_mpc_se2", "grid_mpc_se2", "hybrid_astar"}
    expected |= {"rrt", "rrtstar", "informed_rrtstar", "lbkpiece1", "rrt_simplified"}
    assert expected | {"rrt_reeds_shepp"} == set(planners)
    assert summary["problems"] == 4 and 0 <= summary["solvable"] <= 4
    keys = {"success_rate", "collisions", "time_s_median", "length_m_mean", "smoothness_mean"}
    keys |= {"success_rate_solvable", "holonomic", "outcomes", "global_time_s_median"}
    for name, entry in planners.items():
        assert keys | {"aol_mean", "safety_m_mean", "global_time_s_p95"} <= entry.keys()
        assert entry["problems"] == 4, name  # 2 problems x (folded, schedule)
        assert sum(entry["outcomes"].values()) == 4
        assert entry["holonomic"] == (
            name in {"rrt", "rrtstar", "informed_rrtstar"} | {"lbkpiece1", "rrt_simplified"}
        )
    # Our stacks, with the safety filter, touch nothing along the continuously checked motion
    # of every run, reached or not.
    for name in ("npfield_mpc", "grid_mpc", "npfield_mpc_se2", "grid_mpc_se2", "hybrid_astar"):
        assert planners[name]["collisions"] == 0, name
    table = (tmp_path / "table.md").read_text()
    assert all(f"| {name} |" in table for name in planners)
    assert (tmp_path / "summary.json").exists() and (tmp_path / "safety.png").exists()


def test_the_readmes_first_plan_runs_on_a_map_file_with_an_arm_schedule(tmp_path):
    # The README's command as it stands there, on a map_server map and an arm schedule of
    # one's own: a 14 x 11 m room with a block between start and goal, the arm folded, then
    # held to the side from 4 s.
    import re
    import shlex

    from PIL import Image

    readme = (Path(__file__).parent.parent / "README.md").read_text()
    line = re.search(r"^npfield-wb plan --map my_map\.yaml .*$", readme, re.M).group(0)
    pixels = np.full((110, 140), 254, dtype=np.uint8)  # row 0 is the map's top
    pixels[[0, -1], :] = pixels[:, [0, -1]] = 0
    pixels[35:75, 60:80] = 0
    Image.fromarray(pixels).save(tmp_path / "my_map.pgm")
    (tmp_path / "my_map.yaml").write_text(
        "image: my_map.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    folded, side = preset("folded"), preset("side")
    rows = [f"{t}," + ",".join(f"{v:.6f}" for v in q) for t, q in ((0, folded), (4, side))]
    (tmp_path / "arm.csv").write_text("t,q1,q2,q3,q4,q5,q6\n" + "\n".join(rows) + "\n")
    args = shlex.split(line)[1:]
    result = subprocess.run(
        [sys.executable, "-m", "npfield_wb", *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr
    run = json.loads(result.stdout)
    assert run["success"] and not run["collision"], run
    assert (tmp_path / "out" / "plan" / "run.png").exists()
