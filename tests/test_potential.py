"""SDF against brute force; J_o; grid and exact labels against known answers and each other."""

import numpy as np
import pytest
import shapely

from npfield_wb import InputError
from npfield_wb.footprint import RobotDescription, WholeBodyRobot, preset
from npfield_wb.maps import OccupancyGrid, generate_map, signed_distance_field
from npfield_wb.potential import PotentialConfig, repulsive_potential
from npfield_wb.potential.grid_distance import GridDistance
from npfield_wb.potential.whole_body_distance import WholeBodyDistance


def brute_force_sdf(blocked, res):
    rows, cols = np.indices(blocked.shape)
    centres = np.stack([cols, rows], axis=-1).reshape(-1, 2) * res
    flat = blocked.reshape(-1)
    out = np.empty(len(flat))
    for k, p in enumerate(centres):
        others = centres[flat != flat[k]]
        d = np.sqrt(((others - p) ** 2).sum(axis=1)).min() - res / 2
        out[k] = -d if flat[k] else d
    return out.reshape(blocked.shape)


def test_sdf_matches_brute_force_on_random_maps():
    rng = np.random.default_rng(0)
    for _ in range(10):
        blocked = rng.random((13, 17)) < rng.uniform(0.05, 0.5)
        res = rng.choice([0.05, 0.1, 0.2])
        grid = OccupancyGrid(blocked, res)
        np.testing.assert_allclose(signed_distance_field(grid), brute_force_sdf(blocked, res))


def test_sdf_signs_and_degenerate_maps():
    blocked = np.zeros((5, 5), dtype=bool)
    blocked[2, 2] = True
    sdf = signed_distance_field(OccupancyGrid(blocked, 0.1))
    assert sdf[2, 2] == pytest.approx(-0.05) and sdf[2, 3] == pytest.approx(0.05)
    assert sdf[2, 4] == pytest.approx(0.15) and sdf[4, 4] == pytest.approx(
        np.hypot(0.2, 0.2) - 0.05
    )
    assert np.isposinf(signed_distance_field(OccupancyGrid(np.zeros((3, 3)), 0.1))).all()


def test_repulsive_potential_paper_values():
    config = PotentialConfig()
    assert config.scale == 0.1 and config.to_dict()["s"] == 0.1
    assert config.potential(0.1) == pytest.approx(15 * np.pi / 2) == config.unsafe_threshold
    assert config.potential(0.0) == pytest.approx(15 * (np.pi / 2 + np.arctan(10)))
    assert repulsive_potential(5.0) < 0.1 and repulsive_potential(-5.0) > 15 * np.pi - 0.1
    d = np.linspace(-0.3, 0.5, 9)
    np.testing.assert_allclose(config.distance_of(config.potential(d)), d, atol=1e-9)
    assert PotentialConfig(resolution=0.02).scale == 0.02
    assert PotentialConfig(s=0.05).scale == 0.05


BOX_URDF = """<?xml version="1.0"?>
<robot name="box">
  <link name="base_footprint"/>
  <joint name="j" type="fixed"><parent link="base_footprint"/><child link="body"/>
    <origin xyz="0 0 0.2"/></joint>
  <link name="body"><collision><geometry><box size="1.0 0.6 0.3"/></geometry></collision></link>
</robot>
"""


@pytest.fixture(scope="module")
def box_robot(tmp_path_factory):
    path = tmp_path_factory.mktemp("box") / "box.urdf"
    path.write_text(BOX_URDF)
    return WholeBodyRobot(RobotDescription(path, None, ()))


def wall_map(wall_x0=3.0, width_m=0.4):
    # A wall along y at x in [wall_x0, wall_x0 + width_m] on a 6 x 6 m map at 0.05 m.
    blocked = np.zeros((120, 120), dtype=bool)
    c0 = round(wall_x0 / 0.05)
    blocked[:, c0 : c0 + round(width_m / 0.05)] = True
    return OccupancyGrid(blocked, 0.05)


@pytest.mark.parametrize("gap", [0.5, 0.2, 0.03])
def test_box_robot_next_to_a_wall(box_robot, gap):
    labeller = WholeBodyDistance(box_robot, wall_map())
    # Front face at x + 0.5; the wall starts at 3.0.
    result = labeller.distance([[3.0 - 0.5 - gap, 3.0, 0.0], [3.0 - 0.3 - gap, 3.0, np.pi / 2]], [])
    np.testing.assert_allclose(result.distance, [gap, gap], atol=1e-6)
    np.testing.assert_allclose(result.gradient[0], [-1.0, 0.0, 0.0], atol=1e-6)


@pytest.mark.parametrize("depth", [0.05, 0.12])
def test_box_robot_overlapping_a_wall(box_robot, depth):
    labeller = WholeBodyDistance(box_robot, wall_map())
    result = labeller.distance([[3.0 - 0.5 + depth, 3.0, 0.0]], [])
    assert result.distance[0] == pytest.approx(-depth, abs=1e-6)
    np.testing.assert_allclose(result.gradient[0][:2], [-1.0, 0.0], atol=1e-6)


def test_box_robot_deep_inside_a_block(box_robot):
    # Centred in a 2 m thick block: the way out is 1.0 + 0.5 along x, or 1.0 + 0.3 along y... the
    # block spans the whole map height, so only x counts: -(1.0 + 0.5).
    labeller = WholeBodyDistance(box_robot, wall_map(2.0, 2.0))
    assert labeller.distance([[3.0, 3.0, 0.0]], []).distance[0] == pytest.approx(-1.5, abs=1e-6)


def test_far_obstacle_is_found_by_widening_the_search(box_robot):
    blocked = np.zeros((400, 400), dtype=bool)
    blocked[390:, 390:] = True  # one block in the far corner of a 20 m map
    labeller = WholeBodyDistance(box_robot, OccupancyGrid(blocked, 0.05))
    d = labeller.distance([[1.0, 1.0, 0.0]], []).distance[0]
    expected = np.hypot(19.5 - 1.5, 19.5 - 1.3)
    assert d == pytest.approx(expected, abs=1e-6)


@pytest.fixture(scope="module")
def city():
    return generate_map(3)


def random_poses(rng, n, grid):
    xmin, ymin, xmax, ymax = grid.extent
    return np.column_stack(
        [
            rng.uniform(xmin + 1, xmax - 1, n),
            rng.uniform(ymin + 1, ymax - 1, n),
            rng.uniform(-np.pi, np.pi, n),
        ]
    )


def obstacle_shape(grid):
    from npfield_wb.maps.rectangles import merge_rectangles, rectangles_to_world

    boxes = rectangles_to_world(merge_rectangles(grid.blocked), grid.resolution, grid.origin)
    return shapely.union_all([shapely.box(*b) for b in boxes])


@pytest.mark.parametrize("name", ["folded", "outstretched", "side"])
def test_separated_exact_distance_equals_the_polygon_distance(robot, city, name):
    q = preset(name)
    labeller = WholeBodyDistance(robot, city)
    footprint = robot.footprint(q)
    obstacles = obstacle_shape(city)
    rng = np.random.default_rng(4)
    poses = random_poses(rng, 300, city)
    result = labeller.distance(poses, q)
    checked = 0
    for pose, d in zip(poses, result.distance, strict=True):
        if d <= 0:
            continue
        placed = shapely.union_all([shapely.Polygon(p) for p in footprint.placed(*pose)])
        # Wheels are true cylinders for Coal and 32-gons in the polygon: 1 mm apart at most.
        assert d == pytest.approx(placed.distance(obstacles), abs=1.5e-3)
        checked += 1
    assert checked > 50


def test_branch_and_bound_equals_all_pairs(robot, city):
    import coal

    q = preset("outstretched")
    labeller = WholeBodyDistance(robot, city)
    boxes = labeller.obstacles
    request = coal.DistanceRequest()
    request.enable_signed_distance = True
    rng = np.random.default_rng(5)
    poses = random_poses(rng, 40, city)
    result = labeller.distance(poses, q)
    rotations, translations = robot.placements(q)
    for pose, d in zip(poses, result.distance, strict=True):
        c, s = np.cos(pose[2]), np.sin(pose[2])
        base = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
        best = np.inf
        for obj, rot, trans in zip(
            robot.collision_model.geometryObjects, rotations, translations, strict=True
        ):
            tf = coal.Transform3s(base @ rot, base @ trans + [pose[0], pose[1], 0])
            for geometry, box_tf in zip(boxes.geometries, boxes.transforms, strict=True):
                out = coal.DistanceResult()
                best = min(best, coal.distance(obj.geometry, tf, geometry, box_tf, request, out))
        assert d == pytest.approx(best, abs=1e-7)


def test_the_distance_alone_is_the_full_measurements_bit_for_bit(robot, city):
    # Its boxes, bounds and pair order are another code path (compiled, each bound raised to
    # the piece ring's 2D distance where that separates it): its distances must be the
    # branch-and-bound's with witnesses, to the bit, from deep inside a block (where a wrong
    # bound stops the search early) to far from every one; and the same for swept sets.
    rng = np.random.default_rng(21)
    poses = random_poses(rng, 300, city)
    labeller = WholeBodyDistance(robot, city)
    for arm in ("folded", "side", "outstretched"):
        full = labeller.distance(poses, preset(arm)).distance
        assert np.array_equal(labeller.distances(poses, preset(arm)), full)
        measure = labeller.measure(preset(arm))
        assert [measure(*pose) for pose in poses[:40].tolist()] == full[:40].tolist()
    assert full.min() < -0.3 and full.max() > 0.5  # deep inside blocks, and well clear
    # A swept set measures every piece (no pruning of covered ones, which only matters
    # inside a block, or between equally close pieces at Coal's rounding): where clear,
    # it is the least of its configurations' distances.
    both = np.stack([preset("folded"), preset("side")])
    least = np.minimum(*[labeller.distance(poses[:80], q).distance for q in both])
    clear = least > 0
    assert clear.sum() > 20
    swept = labeller.swept(poses[:80], both)
    assert np.allclose(swept[clear], least[clear], rtol=0, atol=1e-9)


def test_gradient_matches_finite_differences(robot, city):
    q = preset("side")
    labeller = WholeBodyDistance(robot, city)
    rng = np.random.default_rng(6)
    poses = random_poses(rng, 400, city)
    result = labeller.distance(poses, q)
    near = np.flatnonzero((result.distance > 0.05) & (result.distance < 0.6))[:25]
    assert len(near) >= 10
    h = 1e-4
    for k in near:
        numeric = []
        for axis in range(3):
            step = np.zeros(3)
            step[axis] = h
            plus = labeller.distance([poses[k] + step], q).distance[0]
            minus = labeller.distance([poses[k] - step], q).distance[0]
            numeric.append((plus - minus) / (2 * h))
        np.testing.assert_allclose(result.gradient[k], numeric, atol=2e-3)


def test_grid_labels_agree_with_exact_ones(robot, city):
    grid_labeller = GridDistance(city)
    exact = WholeBodyDistance(robot, city)
    rng = np.random.default_rng(7)
    diagonal = np.sqrt(2) * city.resolution
    for name in ("folded", "outstretched", "side"):
        q = preset(name)
        poses = random_poses(rng, 600, city)
        d_grid, j_grid = grid_labeller.label(robot.footprint(q), poses)
        d_exact = exact.distance(poses, q).distance
        separated = d_exact > 0
        assert separated.sum() > 100
        agree = np.abs(d_grid - d_exact)[separated] <= diagonal
        assert agree.mean() >= 0.99
        np.testing.assert_allclose(j_grid, PotentialConfig().potential(d_grid))
        # Poses well inside obstacles are flagged by both.
        assert np.all(d_grid[d_exact < -diagonal] < 0)


def test_grid_labels_on_a_refined_map_close_in_on_the_exact_distance(robot):
    # A 2 cm grid of the same obstacles samples distances and the footprint five times finer:
    # its error near obstacles shrinks with the cell, which is what the resolution ablation
    # buys. Poses stay clear of the map's edge, which the grid counts as an obstacle.
    coarse = generate_map(11).window((7.0, 7.0), 100, 0.1)
    fine = coarse.refined(5)
    exact = WholeBodyDistance(robot, coarse)
    rng = np.random.default_rng(0)
    potential = PotentialConfig(s=0.1)
    x0, y0, x1, y1 = coarse.extent
    for name in ("folded", "outstretched", "side"):
        q, footprint = preset(name), robot.footprint(preset(name))
        xy = rng.uniform([x0 + 1.5, y0 + 1.5], [x1 - 1.5, y1 - 1.5], (1500, 2))
        poses = np.column_stack([xy, rng.uniform(-3, 3, 1500)])
        d_exact = exact.distance(poses, q).distance
        near = (d_exact > -0.1) & (d_exact < 0.5)
        assert near.sum() > 100
        errors = []
        for grid in (coarse, fine):
            d, _ = GridDistance(grid, potential).label(footprint, poses)
            errors.append(np.abs(d - d_exact)[near])
            assert errors[-1].max() <= 2 * grid.resolution
        assert np.median(errors[1]) < np.median(errors[0]) / 3


def test_grid_label_of_a_known_wall(robot):
    grid = wall_map()  # wall from x = 3.0, 0.05 m cells
    labeller = GridDistance(grid)
    footprint = robot.footprint(preset("folded"))
    gap = 0.4
    d, _ = labeller.label(footprint, [[3.0 - footprint.bbox[2] - gap, 3.0, 0.0]])
    assert d[0] == pytest.approx(gap, abs=grid.resolution)


def test_integral_aggregation_counts_each_cell_once(robot):
    grid = wall_map()
    integral = GridDistance(grid, PotentialConfig(aggregation="integral", resolution=0.05))
    footprint = robot.footprint(preset("folded"))
    far, near = integral.label(footprint, [[1.0, 3.0, 0.0], [2.44, 3.0, 0.0]])[1]
    assert 0 < far < near
    # J_o decays like 1 / d: 1.5 m from the wall the sum over the cells is a small fraction.
    assert far < 0.2 * near


def test_distances_refuse_poses_that_are_not_finite_rows_of_three():
    robot = WholeBodyRobot()
    occupied = np.zeros((40, 40), dtype=bool)
    occupied[:, 35:] = True
    grid = OccupancyGrid(occupied, 0.1)
    exact = WholeBodyDistance(robot, grid)
    q = preset("folded")
    # Before: a NaN pose measured 0.0 m (a contact), and the grid raised an IndexError.
    with pytest.raises(InputError, match=r"row 1 is \[nan, 2.0, 0.0\], not finite"):
        exact.distance([[1.5, 2.0, 0.0], [np.nan, 2.0, 0.0]], q)
    with pytest.raises(InputError, match="not finite"):
        GridDistance(grid).label(robot.footprint(q), [[1.5, np.inf, 0.0]])
    with pytest.raises(InputError, match="must be \\(N, 3\\) rows"):
        exact.distance([[1.5, 2.0]], q)
    with pytest.raises(InputError, match="chunk must be a positive integer"):
        GridDistance(grid).label(robot.footprint(q), [[1.5, 2.0, 0.0]], chunk=-1)
    with pytest.raises(InputError, match="search_m must be positive"):
        WholeBodyDistance(robot, grid, search_m=0.0)  # before: the search never ended
    assert exact.along(np.zeros((0, 3)), np.zeros((0, 6))).distance.shape == (0,)
    assert exact.distance([[1.5, 2.0, 0.0]], q).distance[0] > 0.5  # a finite pose still measures
