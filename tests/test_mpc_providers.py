"""Potential providers: the pose table, its spline, the grid and NPField providers in the MPC."""

import numpy as np
import pytest
import shapely
from scipy.ndimage import minimum_filter

from npfield_wb import InputError
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.maps.generate import generate_map
from npfield_wb.mpc.dynamics import simulate
from npfield_wb.mpc.grid_provider import GridPotentialProvider, GridProviderConfig, table_spline
from npfield_wb.mpc.npfield_provider import NPFieldProvider
from npfield_wb.mpc.reference import reference_states
from npfield_wb.mpc.solver import MPC, MPCConfig
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.grid_distance import GridDistance
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.pose_table import footprint_minimum, obstacle_inside, pose_table
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop


@pytest.fixture(scope="module")
def small_map():
    return generate_map(11).window((7.0, 7.0), 60, 0.1)


@pytest.mark.parametrize("aggregation", ["max", "integral"])
def test_pose_table_equals_the_grid_labels_at_cell_centres(robot, small_map, aggregation):
    footprint = robot.footprint(preset("outstretched"))
    config = PotentialConfig(aggregation=aggregation)
    table = pose_table(small_map, footprint, headings=24, config=config, pad=2)
    assert table.potential.shape == (24, 64, 64)
    rng = np.random.default_rng(0)
    # Footprints inside the map (the labeller folds everything beyond the edge into one ring).
    reach = int(np.ceil(footprint.radius_m / 0.1)) + 3
    k = rng.integers(24, size=800)
    if aggregation == "integral":
        # At axis-aligned headings sample points sit exactly on cell borders, where rounding
        # decides which cell counts; the sum (unlike the minimum) sees that.
        k = k[k % 6 != 0]
    i, j = (rng.integers(reach, 64 - reach, size=len(k)) for _ in range(2))
    poses = np.column_stack(
        [table.x0 + j * table.resolution, table.y0 + i * table.resolution, table.headings[k]]
    )
    distance, potential = GridDistance(small_map, config).label(footprint, poses)
    np.testing.assert_allclose(table.distance[k, i, j], distance, atol=1e-12)
    np.testing.assert_allclose(table.potential[k, i, j], potential, atol=1e-9)
    # Some of those poses collide and some are free: the comparison is not vacuous.
    assert (distance < 0).any() and (distance > 0.3).any()


def test_footprint_minimum_equals_scipy_minimum_filter():
    rng = np.random.default_rng(4)
    field = rng.normal(size=(40, 50))
    reach = 6
    masks = [rng.random((13, 13)) < p for p in (0.05, 0.4, 0.9)]
    masks.append(np.zeros((13, 13), dtype=bool))
    masks[-1][6, 6] = True  # the base's own cell only
    offsets = [np.argwhere(m) - reach for m in masks]
    table = footprint_minimum(field, offsets, reach)
    for k, mask in enumerate(masks):
        expected = minimum_filter(field, footprint=mask, mode="nearest")[reach:-reach, reach:-reach]
        np.testing.assert_array_equal(table[k], expected)
    # A small integer field keeps its dtype (obstacle_inside's).
    small = (field > 0.5).astype(np.uint8)
    table = footprint_minimum(small, offsets, reach)
    assert table.dtype == np.uint8
    for k, mask in enumerate(masks):
        expected = minimum_filter(small, footprint=mask, mode="nearest")[reach:-reach, reach:-reach]
        np.testing.assert_array_equal(table[k], expected)
    for cells, needle in (
        (np.array([[0, 7]]), "beyond 6 cells"),
        (np.zeros((0, 2), dtype=int), "is empty"),
        (np.array([0, 1, 2]), r"\(M, 2\) integers"),
        (np.array([[0.5, 1.0]]), r"\(M, 2\) integers"),
    ):
        with pytest.raises(InputError, match=needle):
            footprint_minimum(field, [cells], reach)
    with pytest.raises(InputError, match="no cell 30 cells from its edge"):
        footprint_minimum(field, offsets, 30)


@pytest.mark.parametrize("depth", [0.0, 0.05])
def test_obstacle_inside_marks_the_poses_holding_a_blocked_cell_centre_that_deep(
    robot, small_map, depth
):
    footprint = robot.footprint(preset("side"))
    inside = obstacle_inside(small_map, footprint, 24, depth)
    table = pose_table(small_map, footprint, headings=24)
    assert inside.shape == table.distance.shape
    rows, cols = np.nonzero(small_map.blocked)
    centres = np.column_stack(
        [table.x0 + cols * table.resolution, table.y0 + rows * table.resolution]
    )
    eroded = footprint.polygon.buffer(-depth)
    rng = np.random.default_rng(2)
    k, i, j = (rng.integers(n, size=600) for n in inside.shape)
    expected = []
    for kk, ii, jj in zip(k, i, j, strict=True):
        placed = shapely.affinity.rotate(
            eroded, table.headings[kk], origin=(0.0, 0.0), use_radians=True
        )
        placed = shapely.affinity.translate(
            placed, table.x0 + jj * table.resolution, table.y0 + ii * table.resolution
        )
        expected.append(bool(shapely.contains_xy(placed, centres[:, 0], centres[:, 1]).any()))
    np.testing.assert_array_equal(inside[k, i, j], expected)
    assert 50 < sum(expected) < 550  # both kinds of pose are compared
    with pytest.raises(InputError, match="depth inside the footprint"):
        obstacle_inside(small_map, footprint, 24, -0.1)


def test_default_grid_provider_is_the_spline_of_the_map_resolution_table(robot, small_map):
    # The resolution option leaves the default as it was: the table on the map itself, s = 0.1.
    q = preset("side")
    provider = GridPotentialProvider(robot, small_map, [q])
    table = pose_table(small_map, robot.footprint(q), 48, None, pad=3, outside_is_obstacle=False)
    spline = table_spline(table)
    rng = np.random.default_rng(6)
    x0, y0, x1, y1 = small_map.extent
    for pose in rng.uniform([x0 + 1, y0 + 1, -3.0], [x1 - 1, y1 - 1, 3.0], (20, 3)):
        value, gradient = provider.function()(pose, [0.0])
        expected_value, expected_gradient = spline(pose)
        assert float(value) == pytest.approx(float(expected_value), abs=1e-12)
        np.testing.assert_allclose(np.asarray(gradient), np.asarray(expected_gradient), atol=1e-12)


def test_grid_provider_on_2cm_tables_is_closer_to_the_exact_distance(robot, small_map):
    # The same map and potential (s = 0.1 m), tabulated at 2 cm instead of 10 cm: read back
    # as a distance, the spline's potential lies nearer Coal's exact whole-body distance.
    q = preset("outstretched")
    rng = np.random.default_rng(5)
    x0, y0, x1, y1 = small_map.extent
    poses = np.column_stack(
        [rng.uniform(x0 + 1.5, x1 - 1.5, 3000), rng.uniform(y0 + 1.5, y1 - 1.5, 3000)]
    )
    poses = np.column_stack([poses, rng.uniform(-3.0, 3.0, 3000)])
    exact = WholeBodyDistance(robot, small_map).distance(poses, q).distance
    chosen = (exact > 0.0) & (exact < 0.3)
    near = poses[chosen]
    assert len(near) > 100
    errors = []
    for resolution in (None, 0.02):
        provider = GridPotentialProvider(
            robot, small_map, [q], GridProviderConfig(resolution=resolution)
        )
        j = provider.function().map(len(near))(near.T, np.zeros((1, len(near))))[0]
        distance = PotentialConfig(s=0.1).distance_of(np.asarray(j).ravel())
        errors.append(np.abs(distance - exact[chosen]))
    assert np.median(errors[1]) < 0.02 and np.median(errors[1]) < np.median(errors[0]) / 2
    with pytest.raises(InputError, match=r"map's 0\.1 m cells and divide them evenly"):
        GridPotentialProvider(robot, small_map, [q], GridProviderConfig(resolution=0.03))
    with pytest.raises(InputError, match="must be positive"):
        GridProviderConfig(resolution=float("nan"))


def test_table_spline_gradient_periodicity_and_no_overshoot(robot, small_map):
    table = pose_table(small_map, robot.footprint(preset("side")), headings=24, pad=3)
    spline = table_spline(table)
    rng = np.random.default_rng(1)
    for _ in range(20):
        offset = np.r_[rng.uniform(0.5, 5.5, 2), rng.uniform(-3.0, 3.0)]
        pose = np.array([table.x0, table.y0, 0.0]) + offset
        value, gradient = (np.asarray(v).ravel() for v in spline(pose))
        numeric = [
            (float(spline(pose + 1e-6 * e)[0]) - float(spline(pose - 1e-6 * e)[0])) / 2e-6
            for e in np.eye(3)
        ]
        np.testing.assert_allclose(gradient, numeric, rtol=1e-5, atol=1e-6)
        wrapped = float(spline(pose + np.array([0.0, 0.0, 2 * np.pi]))[0])
        assert wrapped == pytest.approx(value[0], abs=1e-9)
        assert table.potential.min() - 1e-9 <= value[0] <= table.potential.max() + 1e-9


def test_grid_provider_table_choice_and_an_arm_it_was_not_built_for(robot, small_map):
    qs = [preset("folded"), preset("outstretched")]
    provider = GridPotentialProvider(robot, small_map, qs)
    arm = np.array([qs[1]] * 3 + [qs[0]] * 2)
    stage = provider.step_parameters(small_map, np.zeros(3), arm).stage
    assert stage.shape == (5, 1)
    # Each stage names its table in the provider's own order of configurations.
    for q, row in zip(arm, stage, strict=True):
        assert np.all(provider.configurations[int(row[0])] == q)
    # The potential is that table's spline.
    pose = np.array([3.0, 2.0, 0.4])
    for k in range(2):
        table = table_spline(GridProviderConfig().table(small_map, robot.footprint(qs[k])))
        j = float(provider.function()(pose, [k])[0])
        assert j == pytest.approx(float(table(pose)[0]), rel=1e-12)
    # An arm it was not built for gets a table of its own, built in the step that meets it.
    side = preset("side")
    slot = int(provider.step_parameters(small_map, np.zeros(3), [side, side]).stage[0, 0])
    assert slot == 2 and provider.stats()["tables_built"] == 1
    table = table_spline(GridProviderConfig().table(small_map, robot.footprint(side)))
    j = float(provider.function()(pose, [slot])[0])
    assert j == pytest.approx(float(table(pose)[0]), rel=1e-12)
    # Met again, it is not built again.
    provider.step_parameters(small_map, np.zeros(3), [side])
    assert provider.stats()["tables_built"] == 1


def test_npfield_provider_matches_the_model_and_tells_arms_apart(robot):
    npfield = NPField()
    provider = NPFieldProvider(npfield, robot)
    grid = generate_map(12)
    pose = np.array([7.0, 7.0, 0.3])
    arm = np.array([preset("folded")] * 2 + [preset("outstretched")] * 2)
    stage = provider.step_parameters(grid, pose, arm).stage
    # The same window for every stage; a different scene bias once the arm differs.
    assert np.all(stage[:, :2] == stage[0, :2])
    assert np.array_equal(stage[0], stage[1])
    assert np.abs(stage[1, 2:] - stage[2, 2:]).max() > 1e-3
    local = pose - np.r_[stage[0, :2], 0.0]
    value, gradient = npfield.potential_local(local[None], stage[2, 2:][None])
    j, dj = (np.asarray(v).ravel() for v in provider.function()(pose, stage[2]))
    shifted = value[0] - 2.0  # the provider's default dead zone
    clamp = 0.5 * (shifted + np.sqrt(shifted**2 + 0.25))
    assert j[0] == pytest.approx(clamp, rel=1e-9)
    np.testing.assert_allclose(
        dj, gradient[0] * 0.5 * (1 + shifted / np.sqrt(shifted**2 + 0.25)), rtol=1e-6
    )


def test_npfield_values_for_the_solver_equal_its_casadi_function(robot):
    # The MPC evaluates the potential of all stages through `values_and_gradients` and
    # `values` (numpy matrix products); they must be the provider's function.
    provider = NPFieldProvider(NPField(), robot)
    grid = generate_map(12)
    arm = np.array([preset("folded")] * 10 + [preset("side")] * 10 + [preset("outstretched")] * 10)
    rng = np.random.default_rng(4)
    poses = np.column_stack([rng.uniform(4.0, 10.0, (30, 2)), rng.uniform(-np.pi, np.pi, 30)])
    stage = provider.step_parameters(grid, np.array([7.0, 7.0, 0.3]), arm).stage
    value, gradient = provider.values_and_gradients(poses, stage)
    exact = [provider.function()(pose, row) for pose, row in zip(poses, stage, strict=True)]
    j = np.array([float(e[0]) for e in exact])
    dj = np.array([np.asarray(e[1]).ravel() for e in exact])
    assert np.ptp(j) > 1.0  # poses near obstacles and far from them
    np.testing.assert_allclose(value, j, rtol=1e-10, atol=1e-10)
    np.testing.assert_allclose(gradient, dj, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(provider.values(poses, stage), j, rtol=1e-10, atol=1e-10)


def test_a_start_inside_an_obstacle_still_leaves_it(robot):
    # A wall above y = 1.2 m; the base's left side (half-width 0.34 m) starts 0.14 m inside.
    blocked = np.zeros((40, 80), dtype=bool)
    blocked[12:, 20:60] = True
    grid = OccupancyGrid(blocked, 0.1)
    q = preset("folded")
    provider = GridPotentialProvider(robot, grid, [q])
    mpc = MPC(provider, MPCConfig())
    exact = WholeBodyDistance(robot, grid)
    state = np.array([2.5, 1.0, 0.0, 0.0])
    path = np.array([[2.5, 0.6], [7.5, 0.6]])
    assert exact.distance(state[None, [0, 1, 3]], q).distance[0] < -0.05
    for _ in range(40):
        reference = reference_states(path, state[:2], 0.3, 0.1, 30)
        plan = mpc.solve(state, reference, provider.step_parameters(grid, None, [q] * 30))
        assert plan.success and np.all(np.isfinite(plan.controls))
        state = simulate(mpc.config.vehicle(), state, plan.controls[:1], 0.1)[-1]
    assert exact.distance(state[None, [0, 1, 3]], q).distance[0] > 0.05


def test_an_arm_change_midway_is_planned_without_collision(robot):
    # A corridor from y = 0.5 to 2.2 m. After 3 s the arm reaches out to the left, 0.86 m from
    # the base's centre line: the base must then keep below y = 1.34 m.
    blocked = np.zeros((30, 120), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[:5, :] = blocked[22:, :] = True
    grid = OccupancyGrid(blocked, 0.1)
    schedule = ArmSchedule(np.array([0.0, 3.0]), np.array([preset("folded"), preset("side")]))
    provider = GridPotentialProvider(robot, grid, schedule.configurations)
    runs = {}
    for name, planned in (("aware", schedule), ("folded", ArmSchedule.constant(preset("folded")))):
        runs[name] = run_closed_loop(
            grid,
            robot,
            provider,
            (1.2, 1.5, 0.0),
            (10.5, 1.1, 0.0),
            schedule,
            loop=LoopConfig(time_limit_s=40, global_path=GlobalPathConfig(margin_m=0.0)),
            planned_schedule=planned,
        ).metrics()
    assert runs["aware"]["success"] and not runs["aware"]["collision"], runs["aware"]
    assert runs["aware"]["arm_holds"] == 0
    # Planned as if the arm stayed folded, the robot is where the side arm would hit the
    # wall when the schedule wants it out: the loop holds the arm instead of hitting.
    assert runs["folded"]["arm_holds"] > 0 and not runs["folded"]["collision"], runs["folded"]


def test_a_plan_into_a_wall_is_not_sent_the_robot_brakes(robot):
    # A wall from x = 3 m; the reference runs through it and the potential weighs almost
    # nothing, so the solver plans straight into the wall.
    blocked = np.zeros((30, 80), dtype=bool)
    blocked[:, 30:] = True
    grid = OccupancyGrid(blocked, 0.1)
    q = preset("folded")
    provider = GridPotentialProvider(robot, grid, [q])
    exact = WholeBodyDistance(robot, grid)
    path = np.array([[1.0, 1.5], [7.5, 1.5]])
    closest = {}
    for name, contact in (("guarded", MPCConfig().contact_potential), ("unguarded", None)):
        mpc = MPC(provider, MPCConfig(potential_weight=0.01, contact_potential=contact))
        state = np.array([1.2, 1.5, 0.8, 0.0])
        distances, braked = [], 0
        for _ in range(25):
            reference = reference_states(path, state[:2], 1.0, 0.1, 30)
            plan = mpc.solve(state, reference, provider.step_parameters(grid, None, [q] * 30))
            braked += plan.braked
            assert np.all(np.isfinite(plan.controls)) and plan.potential.shape == (30,)
            state = simulate(mpc.config.vehicle(), state, plan.controls[:1], 0.1)[-1]
            distances.append(exact.distance(state[None, [0, 1, 3]], q).distance[0])
        closest[name] = (min(distances), braked)
    assert closest["unguarded"][0] < 0 and closest["unguarded"][1] == 0
    assert closest["guarded"][0] > 0 and closest["guarded"][1] > 0


def test_both_potentials_see_beyond_an_open_map_edge_as_free_space(robot):
    # The exact distance, the planner and the safety filter see no obstacle beyond a map's
    # edge; a potential that saw a wall there held robots whose arm reached past an open edge
    # off their goals. Each potential must equal its value on the map with free space around.
    cut = generate_map(12).cropped((3.0, 3.0), (9.0, 9.0))  # cut through obstacles and free space
    occupied = cut.occupied.copy()
    occupied[:3], occupied[-3:], occupied[:, :3], occupied[:, -3:] = False, False, False, False
    grid = OccupancyGrid(occupied, cut.resolution, cut.origin)  # open all round
    wider = grid.framed(30)  # what its open edge stands for
    q = preset("outstretched")
    rng = np.random.default_rng(8)
    x0, y0, x1, _ = grid.extent
    # Base poses inside the map, within the outstretched arm's reach (1.26 m) of its edge.
    xy = rng.uniform([x0 + 0.3, y0 + 0.3], [x1 - 0.3, y0 + 1.0], (40, 2))
    poses = np.column_stack([xy, rng.uniform(-np.pi, np.pi, 40)])

    def values(provider, g):
        # Each pose with the window (or table) a control step there would use.
        return np.array(
            [
                provider.values(p[None], provider.step_parameters(g, p, q[None]).stage)[0]
                for p in poses
            ]
        )

    npfield = NPField()
    for make in (
        lambda g: GridPotentialProvider(robot, g, [q]),
        lambda g: NPFieldProvider(npfield, robot),
    ):
        on_map, with_space = (values(make(g), g) for g in (grid, wider))
        np.testing.assert_allclose(on_map, with_space, rtol=1e-9, atol=1e-9)
    # The arm reaches past the edge: where the edge is a wall, both see a contact.
    walled = grid.closed(1)
    assert values(GridPotentialProvider(robot, walled, [q]), walled).max() > 40.0
    assert values(NPFieldProvider(npfield, robot), walled).max() > 40.0
    # The model's window continues a walled edge outward, as the training windows (on maps
    # closed by walls) showed what lies beyond it.
    for centre in poses[:, :2]:
        window = npfield.window_at(walled, centre).blocked
        assert np.array_equal(window, walled.window(centre, 50, 0.1).blocked)


def test_npfield_provider_keeps_the_scene_bias_while_the_window_stays(robot):
    grid = generate_map(3).window((7.0, 7.0), 140, 0.1)
    provider = NPFieldProvider(NPField(), robot)
    folded, side = preset("folded"), preset("side")
    pose = np.array([7.0, 7.0, 0.3])
    first = provider.step_parameters(grid, pose, np.stack([folded] * 30))
    # A small move keeps the window: the bias is the kept one, not encoded again.
    again = provider.step_parameters(grid, pose + [0.1, 0.0, 0.2], np.stack([folded] * 30))
    assert again.encode_s < first.encode_s and np.array_equal(again.stage, first.stage)
    # A new arm within the same window is encoded, and equals a fresh provider's bias.
    mixed = provider.step_parameters(grid, pose, np.stack([folded] * 10 + [side] * 20))
    fresh = NPFieldProvider(NPField(), robot).step_parameters(grid, pose, np.stack([side] * 30))
    np.testing.assert_allclose(mixed.stage[10:], fresh.stage[10:], atol=1e-6)
    np.testing.assert_array_equal(mixed.stage[:10], first.stage[:10])
