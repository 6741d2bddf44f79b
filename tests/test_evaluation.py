"""The evaluation's contact classes (a contact made by the arm alone, the base clear), and its
truth beyond a map's edge."""

import numpy as np
import pytest

from npfield_wb.footprint.arm_poses import preset
from npfield_wb.learning.evaluation import EvalConfig, base_clear, evaluate, metrics
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance


def test_a_contact_of_the_arm_alone_is_told_from_one_of_the_base(robot):
    occ = np.zeros((60, 60), dtype=bool)
    occ[29:31, 40:42] = True  # a 0.2 m block at x = 4.0-4.2 m, y = 2.9-3.1 m
    grid = OccupancyGrid(occ, 0.1)
    boxes = ObstacleBoxes(grid)
    q = preset("outstretched")
    footprint = robot.footprint(q)
    reach = footprint.polygon.bounds[2]  # the arm's tip, ahead of the base
    base_front = robot.base_outline.polygon.bounds[2]
    assert reach > base_front + 0.3
    # The tip 5 cm into the block, the base well short of it; then the base itself on it.
    arm_in = [4.05 - reach, 3.0, 0.0]
    base_in = [4.1 - base_front + 0.05, 3.0, 0.0]
    clear = [1.0, 1.0, 0.0]
    poses = np.array([arm_in, base_in, clear])
    exact = WholeBodyDistance(robot, boxes).distance(poses, q).distance
    assert exact[0] < 0 and exact[1] < 0 and exact[2] > 0
    np.testing.assert_array_equal(base_clear(robot, boxes, poses), [True, False, True])
    # Its recall: of the contacts where only the arm touches, the share called unsafe.
    config = PotentialConfig()
    unsafe, safe = config.unsafe_threshold + 1.0, 0.0
    zeros = np.zeros((3, 3))
    ascent = np.full((3, 2), np.nan)
    arm_only = np.array([True, False, True])
    missed = metrics(np.array([safe, unsafe, safe]), zeros, exact, ascent, config, arm_only)
    assert missed["arm_only_contacts"] == 1 and missed["arm_only_recall"] == 0.0
    found = metrics(np.array([unsafe, safe, safe]), zeros, exact, ascent, config, arm_only)
    assert found["arm_only_recall"] == 1.0 and found["collision_recall"] == 0.5


def test_beyond_a_maps_edge_the_truth_sees_what_the_field_is_shown(robot):
    # No wall along the edge: blocks near it, so that poses are drawn where footprints reach
    # past it. The field's windows show obstacles there, and so must the exact truth: the map
    # is evaluated as if walled in.
    occ = np.zeros((40, 60), dtype=bool)
    occ[2:6, 10:14] = occ[30:38, 50:54] = occ[18:22, 28:32] = True
    grid = OccupancyGrid(occ, 0.1, name="open edge")
    npfield = NPField()
    config = EvalConfig(poses_per_arm=40, unseen_arms=1)
    reports = [
        evaluate(npfield, robot, [g], config) for g in (grid, grid.closed(npfield.image_size))
    ]
    for arms in ("seen_arms", "unseen_arms"):
        open_edge, walled = reports[0][arms], reports[1][arms]
        assert open_edge.keys() == walled.keys()
        for key, value in open_edge.items():
            # Counts equal; figures to Coal's tolerance (the frame's boxes are cut differently).
            assert value == pytest.approx(walled[key], rel=1e-5, abs=1e-9), key
    assert reports[0]["seen_arms"]["positives"] > 0
