"""Footprints: known answers, the issue's geometric claims, image vs polygon."""

import numpy as np
import pinocchio as pin
import pytest
import shapely

from npfield_wb.footprint import preset, rasterize_convex, sample_arm_configurations

# Published Husky dimensions (husky_description).
CHASSIS_X, CHASSIS_Y = 0.9874, 0.5709
TRACK, WHEEL_WIDTH, WHEEL_RADIUS = 0.5708, 0.1143, 0.1651
FRONT_BUMPER_X = 0.48
# UR5 published link lengths.
UR5_A2, UR5_A3, UR5_D1 = 0.425, 0.39225, 0.089159
ARM_BASE_X = 0.0812 + 0.3058


def test_base_below_the_top_plate_has_the_hand_computed_area(robot):
    # Below 0.30 m only the chassis box and the wheels' outer parts count (arm and plate are cut).
    footprint = robot.footprint(preset("outstretched"), max_height=0.30)
    wheel_outside = (TRACK / 2 + WHEEL_WIDTH / 2) - CHASSIS_Y / 2
    expected = CHASSIS_X * CHASSIS_Y + 4 * wheel_outside * 2 * WHEEL_RADIUS
    assert footprint.area_m2 == pytest.approx(expected, abs=1e-6)
    np.testing.assert_allclose(
        footprint.bbox,
        [-CHASSIS_X / 2, -(TRACK + WHEEL_WIDTH) / 2, CHASSIS_X / 2, (TRACK + WHEEL_WIDTH) / 2],
        atol=1e-9,
    )


def test_folded_stays_within_the_husky_outline(robot):
    footprint = robot.footprint(preset("folded"))
    xmin, ymin, xmax, ymax = footprint.bbox
    assert xmax - xmin == pytest.approx(0.99, abs=0.03)
    assert ymax - ymin == pytest.approx(0.67, abs=0.03)
    assert all(v < 1e-6 for v in footprint.reach_beyond_chassis.values())


def test_outstretched_reaches_past_the_front_bumper(robot):
    footprint = robot.footprint(preset("outstretched"))
    assert footprint.bbox[2] - FRONT_BUMPER_X >= 0.5
    assert footprint.reach_beyond_chassis["front"] >= 0.5
    # A thin protrusion, not a hull around the whole robot: the union is far from convex.
    hull_area = footprint.polygon.convex_hull.area
    assert footprint.area_m2 < 0.8 * hull_area


def test_straight_arm_has_the_ur5_link_lengths(robot):
    q = np.array([np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0])
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, q)

    def where(link):
        return data.oMf[robot.model.getFrameId(link)].translation

    shoulder, wrist = where("ur5_shoulder_link"), where("ur5_wrist_1_link")
    assert wrist[0] - shoulder[0] == pytest.approx(UR5_A2 + UR5_A3, abs=1e-9)
    assert shoulder[2] - where("ur5_base_link")[2] == pytest.approx(UR5_D1, abs=1e-9)
    # The footprint ends a wrist-housing radius (UR5 wrist: about 4.5 cm) past the wrist axis.
    overhang = robot.footprint(q).bbox[2] - (ARM_BASE_X + UR5_A2 + UR5_A3)
    assert 0.03 < overhang < 0.06


def test_random_configurations_are_valid_and_contain_the_chassis(robot):
    qs = sample_arm_configurations(robot, 100, seed=11)
    assert qs.shape == (100, 6)
    assert np.all(qs >= robot.lower) and np.all(qs <= robot.upper)
    chassis = robot.base_outline.polygon
    for q in qs:
        assert robot.self_collisions(q) == []
        assert robot.ground_clearance(q) >= robot.ground_margin
        footprint = robot.footprint(q)
        assert footprint.polygon.buffer(1e-9).contains(chassis)


def test_sampling_is_reproducible(robot):
    a = sample_arm_configurations(robot, 5, seed=3)
    b = sample_arm_configurations(robot, 5, seed=3)
    c = sample_arm_configurations(robot, 5, seed=4)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


@pytest.mark.parametrize("resolution,size", [(0.10, 50), (0.02, 256)])
@pytest.mark.parametrize("name", ["folded", "outstretched", "side"])
def test_image_area_matches_polygon_area(robot, name, resolution, size):
    footprint = robot.footprint(preset(name))
    image = footprint.image(resolution, size)
    assert image.shape == (size, size) and image.dtype == bool
    image_area = image.sum() * resolution**2
    # Centre sampling errs by at most a band of one cell along the perimeter.
    assert abs(image_area - footprint.area_m2) <= footprint.polygon.length * resolution


def test_image_orientation_row_zero_is_the_bottom(robot):
    image = robot.footprint(preset("side")).image(0.10, 50)  # the arm sticks out to +y (left)
    rows = np.flatnonzero(image.any(axis=1))
    assert rows.max() - 25 > 25 - rows.min() + 3
    image = robot.footprint(preset("outstretched")).image(0.10, 50)  # +x: columns to the right
    cols = np.flatnonzero(image.any(axis=0))
    assert cols.max() - 25 > 25 - cols.min() + 3


def test_rasterize_a_known_square():
    square = np.array([[0.0, 0.0], [0.3, 0.0], [0.3, 0.2], [0.0, 0.2]])
    image = rasterize_convex([square], 0.1, 10)
    expected = np.zeros((10, 10), dtype=bool)
    expected[5:7, 5:8] = True  # cells whose centres are inside [0, 0.3] x [0, 0.2]
    np.testing.assert_array_equal(image, expected)


def test_max_height_drops_a_raised_arm(robot):
    q = preset("outstretched")  # upper arm and forearm at shoulder height, wrist hanging down
    below_arm = robot.footprint(q, max_height=0.30)
    assert below_arm.bbox[2] == pytest.approx(CHASSIS_X / 2)
    # At 0.40 m the horizontal links are cut away but the hanging wrist is kept: an island.
    wrist_only = robot.footprint(q, max_height=0.40)
    assert not wrist_only.polygon.contains(shapely.Point(0.8, 0.0))
    assert wrist_only.bbox[2] > 1.2
    assert isinstance(wrist_only.polygon, shapely.MultiPolygon)
    assert robot.footprint(q, max_height=0.60).polygon.contains(shapely.Point(0.8, 0.0))


def test_polygon_rings_and_cells_are_json_ready(robot):
    footprint = robot.footprint(preset("outstretched"))
    rings = footprint.rings()
    assert rings and all(r[0] == r[-1] for r in rings)
    assert shapely.Polygon(rings[0]).area == pytest.approx(footprint.area_m2, rel=1e-9)
    cells = footprint.cells(0.1, 50)
    assert len(cells) == footprint.image(0.1, 50).sum()


def test_placed_footprint_is_rotated_and_translated(robot):
    footprint = robot.footprint(preset("outstretched"))
    placed = footprint.placed(2.0, 1.0, np.pi / 2)
    points = np.concatenate(placed)
    # Forward (+x in the base frame) becomes +y in the world.
    assert points[:, 1].max() == pytest.approx(1.0 + footprint.bbox[2], abs=1e-9)


def test_a_thin_link_between_cell_centres_still_shows_in_the_overlap_raster():
    # A 3 cm sliver along x between two rows of cell centres (centres at y = 0.05, 0.15).
    sliver = np.array([[0.0, 0.085], [0.6, 0.085], [0.6, 0.115], [0.0, 0.115]])
    assert not rasterize_convex([sliver], 0.1, 20).any()
    marked = rasterize_convex([sliver], 0.1, 20, raster="overlap")
    # Rows 10 (y 0-0.1) and 11 (0.1-0.2), columns 10-15 (x 0-0.6): the cells it overlaps.
    expected = np.zeros((20, 20), dtype=bool)
    expected[10:12, 10:16] = True
    np.testing.assert_array_equal(marked, expected)


@pytest.mark.parametrize("swept", [False, True])
def test_the_overlap_raster_marks_exactly_the_cells_the_footprint_overlaps(robot, swept):
    from npfield_wb.footprint.footprint import swept_footprint

    qs = sample_arm_configurations(robot, 40, np.random.default_rng(5))
    res, size = 0.1, 50
    centres = (np.arange(size) - size / 2 + 0.5) * res
    x, y = np.meshgrid(centres, centres)
    cells = shapely.box(x - res / 2, y - res / 2, x + res / 2, y + res / 2)
    footprints = [swept_footprint([robot.footprint(q) for q in qs])] if swept else []
    footprints += [robot.footprint(q) for q in qs[:8]]
    for footprint in footprints:
        image = footprint.image(res, size, "overlap")
        overlapped = shapely.intersects(cells, footprint.polygon)
        np.testing.assert_array_equal(image, overlapped)
        assert np.all(image >= footprint.image(res, size))  # it contains the centre raster


def test_thin_arm_links_cover_no_cell_centre_and_the_overlap_raster_shows_each(robot):
    # The links that reach beyond the base, over 40 random valid configurations.
    qs = sample_arm_configurations(robot, 40, np.random.default_rng(11))
    missed = {"centre": 0, "overlap": 0}
    pieces = 0
    for q in qs:
        footprint = robot.footprint(q)
        base = footprint.base.polygon
        for piece in footprint.arm_pieces:
            if len(piece) < 3 or base.contains(shapely.Polygon(piece)):
                continue
            pieces += 1
            for raster in missed:
                missed[raster] += not rasterize_convex([piece], 0.1, 50, raster).any()
    assert pieces > 100 and missed["centre"] > 10 and missed["overlap"] == 0


def test_a_count_of_arm_configurations_that_is_not_a_count_is_refused(robot):
    from npfield_wb import InputError

    # Before: a count of -1 gave 3,931 configurations.
    for bad in (-1, 2.5, True):
        with pytest.raises(InputError, match="must be an integer >= 0"):
            sample_arm_configurations(robot, bad)
    with pytest.raises(InputError, match="seed must be a non-negative integer, got nan"):
        sample_arm_configurations(robot, 1, float("nan"))
    assert sample_arm_configurations(robot, 0).shape == (0, 6)
