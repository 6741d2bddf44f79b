"""An arm that moves while the base drives: trajectories, per-stage footprints, the grid
provider's keys, the swept footprint of the global planner, and the continuous checks."""

import numpy as np
import pytest
from helpers import RecordingPotential, walled_map

from npfield_wb.bench.mpc_study import MPCStudyConfig
from npfield_wb.bench.planning import SWEEP_TIMES_S, PlanningBenchConfig, arm_schedule
from npfield_wb.bench.planning_report import summarise_arm_cases
from npfield_wb.cli import main
from npfield_wb.control.arm_schedule import ArmSchedule, read_arm_schedule, validate_schedule
from npfield_wb.control.controller import Controller, LoopConfig
from npfield_wb.errors import InputError
from npfield_wb.footprint import preset
from npfield_wb.footprint.images import FootprintImages
from npfield_wb.footprint.joint_reach import joint_reaches
from npfield_wb.maps import OccupancyGrid
from npfield_wb.mpc import grid_provider
from npfield_wb.mpc.dynamics import motion_between, step_fractions
from npfield_wb.mpc.grid_provider import GridPotentialProvider, GridProviderConfig, table_spline
from npfield_wb.mpc.npfield_provider import NPFieldProvider
from npfield_wb.mpc.providers import ZeroPotential
from npfield_wb.mpc.solver import MPCConfig
from npfield_wb.planning.arm_motion import ArmMotionPlanner
from npfield_wb.planning.global_path import plan_global_path
from npfield_wb.planning.swept_arm import swept_configurations
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.clearance import motion_clearance
from npfield_wb.sim.closed_loop import run_closed_loop


def _turning(q1_from, q1_to, seconds):
    """The side arm turning its shoulder pan from `q1_from` to `q1_to` in `seconds`."""
    a, b = preset("side").copy(), preset("side").copy()
    a[0], b[0] = q1_from, q1_to
    return ArmSchedule(np.array([0.0, seconds]), np.stack([a, b]), interpolate=True)


def test_an_arm_trajectory_interpolates_between_its_rows(tmp_path):
    path = tmp_path / "arm.csv"
    folded, side = preset("folded"), preset("side")
    rows = [[0.0, *folded], [2.0, *side]]
    path.write_text("t,q1,q2,q3,q4,q5,q6\n" + "\n".join(",".join(map(str, r)) for r in rows))
    trajectory = read_arm_schedule(path, interpolate=True)
    np.testing.assert_allclose(trajectory.at(0.5), folded + 0.25 * (side - folded))
    np.testing.assert_allclose(trajectory.at(5.0), side)
    # The same file as a schedule changes at the row's time instead.
    np.testing.assert_array_equal(read_arm_schedule(path).at(1.9), folded)
    samples = trajectory.sampled(0.1)
    assert samples.shape == (21, 6) and np.allclose(samples[10], trajectory.at(1.0))
    # Before the first row it holds the first (before: extrapolated beyond joint limits).
    np.testing.assert_array_equal(trajectory.at(-1.0), folded)
    with pytest.raises(InputError, match="sampling needs a positive step"):
        trajectory.sampled(0.0)  # before: a ZeroDivisionError
    with pytest.raises(InputError, match="more than 1e6 samples"):
        trajectory.sampled(1e-12)  # before: 7 TiB asked of the allocator


def test_a_bad_trajectory_row_is_named(robot, tmp_path):
    bad = preset("folded").copy()
    bad[1] = 9.0  # beyond the shoulder lift's limit
    schedule = ArmSchedule(np.array([0.0, 1.0]), np.stack([preset("folded"), bad]), True)
    with pytest.raises(InputError, match="arm trajectory row 2"):
        validate_schedule(robot, schedule)
    path = tmp_path / "arm.csv"
    path.write_text("t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n1," + ",".join(map(str, bad)) + "\n")
    code = main(["plan", "--generated", "3", "--arm-trajectory", str(path), "--out", str(tmp_path)])
    assert code == 2


def test_the_cli_names_a_bad_trajectory_row_in_one_line(tmp_path, capsys):
    path = tmp_path / "arm.csv"
    path.write_text("t,q1,q2,q3,q4,q5,q6\n0,0,0,0,0,0,0\n1,0,9,0,0,0,0\n")
    assert main(["plan", "--generated", "3", "--arm-trajectory", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "row 2" in err and "Traceback" not in err


def test_each_stage_has_the_footprint_of_the_arm_at_its_time(robot):
    trajectory = _turning(np.pi, np.pi / 2, 4.0)
    recording = RecordingPotential()
    run = run_closed_loop(
        walled_map(),
        robot,
        recording,
        (1.5, 1.5, 0.0),
        (4.5, 1.5, 0.0),
        trajectory,
        loop=LoopConfig(time_limit_s=3.0, time_factor=0.01),
    )
    dt, n = MPCConfig().dt, MPCConfig().horizon
    assert run.arm_holds == 0
    for step, arm in enumerate(recording.seen[:10]):
        expected = np.stack([trajectory.at(step * dt + k * dt) for k in range(n)])
        np.testing.assert_allclose(arm, expected, atol=1e-12)
        assert len(np.unique(arm, axis=0)) == n  # a different footprint at every stage
        np.testing.assert_allclose(run.arm[step], trajectory.at(step * dt), atol=1e-12)


def test_prepared_footprint_embeddings_equal_the_direct_encoding(robot):
    npfield = NPField()
    grid = walled_map(140)
    trajectory = ArmSchedule(
        np.array([0.0, 3.0]), np.stack([preset("folded"), preset("outstretched")]), True
    )
    provider = NPFieldProvider(npfield, robot)
    provider.prepare(trajectory.sampled(0.1))
    assert provider.stats()["footprints_prepared"] == 31
    pose = np.array([5.0, 7.0, 0.4])
    arm = trajectory.sampled(0.1)[:30]
    stage = provider.step_parameters(grid, pose, arm).stage
    window = npfield.window(grid, pose).blocked
    images = FootprintImages(
        robot, npfield.resolution, npfield.image_size, npfield.footprint_raster
    )
    for k in (0, 7, 29):
        direct = npfield.encode(window[None], images(arm[k])[None])[0]
        np.testing.assert_allclose(stage[k, 2:], direct, atol=1e-6, rtol=0)
    # A batch of pairs encodes as one pair at a time does.
    batch = npfield.encode(np.repeat(window[None], 5, 0), images.of(arm[:5]))
    single = np.stack([npfield.encode(window[None], images(q)[None])[0] for q in arm[:5]])
    np.testing.assert_allclose(batch, single, atol=1e-6, rtol=0)


def test_grid_keys_contain_the_stages_or_are_counted_as_nearest(robot):
    grid = walled_map(80)
    trajectory = _turning(np.pi, np.pi / 2, 3.0)
    stages = trajectory.sampled(0.1)
    provider = GridPotentialProvider(robot, grid, stages[:1])
    provider.prepare(stages)
    stats = provider.stats()
    assert 2 <= stats["key_configurations"] < len(stages) and stats["tables_built"] == 0
    before = provider.function()
    slots = provider.step_parameters(grid, np.array([4.0, 4.0, 0.0]), stages[:30]).stage[:, 0]
    assert provider.function() is not before
    stats = provider.stats()
    assert 1 <= stats["tables_built"] <= stats["key_configurations"]
    keyed = int(np.sum(slots > 0))  # not the configuration it was built for
    assert keyed == 29 and stats["stages_contained"] + stats["stages_nearest"] == keyed
    # A stage said to be contained lies inside its key's footprint; its potential is that
    # key's table.
    pose = np.array([4.0, 4.0, 0.3])
    for q, slot in zip(stages[1:30], slots[1:], strict=True):
        key = provider._keys[int(slot) - 1]
        inside = robot.footprint(key).polygon.contains(robot.footprint(q).polygon)
        assert inside == provider._slot(q)[1]
    last = provider._keys[int(slots[-1]) - 1]
    table = table_spline(GridProviderConfig().table(grid, robot.footprint(last)))
    j = float(provider.function()(pose, slots[-1:])[0])
    assert j == pytest.approx(float(table(pose)[0]), rel=1e-12)


def test_grid_keys_least_recently_used_are_dropped(robot, monkeypatch):
    monkeypatch.setattr(grid_provider, "KEPT_KEY_TABLES", 2)
    grid = walled_map(50)
    stages = _turning(np.pi, np.pi / 2, 3.0).sampled(0.1)
    provider = GridPotentialProvider(robot, grid, stages[:1], GridProviderConfig(headings=8))
    provider.prepare(stages)
    for k in range(0, len(stages) - 3, 3):
        provider.step_parameters(grid, np.array([2.5, 2.5, 0.0]), stages[k : k + 3])
        kept = [s for s in provider._splines[1:] if s is not None]
        assert 1 <= len(kept) <= 3  # two kept, and at most one more the step needs
    assert provider.stats()["tables_built"] >= provider.stats()["key_configurations"] - 1


def test_the_continuous_check_catches_an_arm_that_sweeps_through_a_block(robot):
    # The side arm's pan turns 1.2 rad in 0.2 s while the base stands: the block lies where
    # the arm is between two control steps, not where it is at any of them.
    trajectory = _turning(np.pi, np.pi - 1.2, 0.2)
    pose = np.array([3.0, 3.0, 0.0])
    mid = trajectory.at(0.03)
    points = np.vstack([p for p in robot.footprint(mid).placed(*pose)])
    tip = points[np.argmax(np.linalg.norm(points - pose[:2], axis=1))]
    grid = walled_map()
    blocked = grid.blocked.copy()
    row, col = (tip[::-1] / grid.resolution).astype(int)
    blocked[row, col] = True
    grid = OccupancyGrid(blocked, 0.1)
    arm = np.stack([trajectory.at(t) for t in (0.0, 0.1, 0.2)])
    states = np.tile([pose[0], pose[1], 0.0, pose[2]], (3, 1))
    vehicle = MPCConfig().vehicle()
    ticks = WholeBodyDistance(robot, grid).along(states[:, [0, 1, 3]], arm).distance
    assert ticks.min() > 0.02
    along = motion_clearance(robot, grid, states, np.zeros((3, 2)), arm, vehicle, 0.1)
    assert along.min() > 0.02  # an arm taken to jump between steps misses it
    moving = motion_clearance(
        robot, grid, states, np.zeros((3, 2)), arm, vehicle, 0.1, arm_moves=True
    )
    assert moving.min() < 0
    # The controller's arm check refuses that motion where the robot stands.
    checker = ArmMotionPlanner(robot, grid)
    assert not checker.map_clear(pose, arm[0], arm[1])
    assert checker.map_clear(pose, arm[0], arm[0] + 0.02 * (arm[1] - arm[0]))


def test_the_controller_does_not_sweep_the_arm_into_a_wall_while_the_base_stands(robot):
    grid = walled_map()
    blocked = grid.blocked.copy()
    blocked[38:42, 28:34] = True  # left of the robot, where the side arm turning reaches
    grid = OccupancyGrid(blocked, 0.1)
    trajectory = _turning(np.pi / 2, np.pi, 2.0)  # from the front round to the left
    pose = np.array([3.0, 3.0, 0.0])
    controller = Controller(grid, robot, ZeroPotential(), config=LoopConfig())
    controller.set_arm(trajectory)
    controller.set_goal((4.0, 1.5, 0.0), pose)
    arms = [controller.arm_at(0.0)]
    for step in range(1, 30):
        controller.step(pose, 0.0, 0.1 * step)
        arms.append(controller.arm_q.copy())
    arms = np.array(arms)
    assert arms[:, 0].max() > np.pi / 2 + 0.3  # it moved on as far as it fits
    states = np.tile([pose[0], pose[1], 0.0, pose[2]], (len(arms), 1))
    vehicle = MPCConfig().vehicle()
    driven = motion_clearance(
        robot, grid, states, np.zeros((len(arms), 2)), arms, vehicle, 0.1, arm_moves=True
    )
    assert driven.min() >= controller.kept_m - 1e-9
    unguarded = np.stack([trajectory.at(0.1 * k) for k in range(len(arms))])
    assert (
        motion_clearance(
            robot, grid, states, np.zeros((len(arms), 2)), unguarded, vehicle, 0.1, arm_moves=True
        ).min()
        < 0
    )


def test_a_path_for_a_swept_arm_clears_every_configuration_of_the_sweep(robot):
    blocked = np.zeros((70, 110), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[:, 50:54] = True
    blocked[25:45, 50:54] = False  # a 2 m doorway
    grid = OccupancyGrid(blocked, 0.1)
    trajectory = _turning(np.pi, 2.6, 2.0)
    told = swept_configurations(robot, trajectory.configurations, 0.05)
    reach = joint_reaches(robot)[0]
    assert np.all(np.abs(np.diff(told, axis=0)) @ reach <= 0.05 + 1e-9)
    path = plan_global_path(grid, robot, (2.0, 3.5, 0.0), (9.0, 3.5, 0.0), told, swept_step_m=0.05)
    poses = path.se2.poses
    exact = WholeBodyDistance(robot, grid)
    least = min(exact.distance(poses, q).distance.min() for q in told[::3])
    assert least >= 0.05
    np.testing.assert_allclose(
        exact.swept(poses[:5], told),
        np.min([exact.distance(poses[:5], q).distance for q in told], axis=0),
    )


def test_samples_cover_the_arm_motion_within_each_step():
    vehicle = MPCConfig().vehicle()
    states = np.zeros((3, 4))
    _, step = motion_between(vehicle, states, np.zeros((2, 2)), 0.1, 0.02, 0.02, [0.1, 0.0])
    assert np.sum(step == 0) == 6 and np.sum(step == 1) == 2
    np.testing.assert_allclose(step_fractions(step)[:6], np.linspace(0, 1, 6))


def test_the_sweep_case_is_an_arm_trajectory_in_both_benchmarks():
    sweep = arm_schedule("sweep")
    assert sweep.moving and sweep.duration_s == SWEEP_TIMES_S[-1]
    np.testing.assert_array_equal(sweep.at(8.0), preset("side"))
    assert ("sweep" in PlanningBenchConfig().arm_cases) and sweep.provider_configurations.shape == (
        1,
        6,
    )
    jobs = MPCStudyConfig(scenarios=1, arms=("sweep",), mismatch=False).jobs()
    assert {job[2] for job in jobs} == {"sweep"}
    records = [
        {
            "arm_case": "sweep",
            "planner": "grid_mpc_se2",
            "success": s,
            "collision": False,
            "time_s": 0.01 * (k + 1),
            "step_s_p95": 0.02,
            "provider": {"tables_built": 3},
        }
        for k, s in enumerate((True, False))
    ]
    entry = summarise_arm_cases(records)["sweep"]["grid_mpc_se2"]
    assert entry["success"] == 1 and entry["runs"] == 2 and entry["tables_built"] == 6
    assert entry["step_ms_median"] == pytest.approx(15.0)
