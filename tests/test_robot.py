"""WholeBodyRobot: input checks, collision pairs, self-collision and ground checks."""

import numpy as np
import pinocchio as pin
import pytest

from npfield_wb import InputError
from npfield_wb.footprint import preset


@pytest.mark.parametrize("q", [np.zeros(5), np.zeros(7), [[0.0] * 6, [0.0] * 6], "abc"])
def test_wrong_shape_is_refused(robot, q):
    with pytest.raises(InputError, match=r"expected 6|must be 6 numbers"):
        robot.validate_q(q)


def test_nan_names_the_joint(robot):
    q = np.zeros(6)
    q[3] = np.nan
    with pytest.raises(InputError, match="ur5_wrist_1_joint"):
        robot.validate_q(q)


def test_out_of_limits_names_the_joint(robot):
    q = np.zeros(6)
    q[2] = 3.5  # the elbow is limited to +-pi
    with pytest.raises(InputError, match=r"ur5_elbow_joint.*outside its limits"):
        robot.footprint(q)


def test_adjacent_and_rigidly_joined_pairs_are_not_checked(robot):
    geom = robot.collision_model
    checked = {
        frozenset((robot.pieces[p.first].link, robot.pieces[p.second].link))
        for p in geom.collisionPairs
    }
    assert frozenset(("ur5_base_link", "ur5_shoulder_link")) not in checked
    assert frozenset(("top_plate_link", "ur5_base_link")) not in checked
    assert frozenset(("base_link", "ur5_forearm_link")) in checked
    assert frozenset(("ur5_upper_arm_link", "ur5_wrist_2_link")) in checked


def test_arm_driven_into_the_chassis_collides(robot):
    # Shoulder lift pointing the upper arm down through the top plate.
    q = np.array([np.pi / 2, np.pi / 2, 0.0, 0.0, 0.0, 0.0])
    hits = robot.self_collisions(q)
    assert any("ur5_upper_arm_link" in pair for pair in hits)
    assert not robot.is_valid(q)


def test_arm_reaching_below_the_ground_is_invalid(robot):
    # Arm out to the side, tilted down: the wrist goes below the floor but touches no link.
    q = np.array([np.pi, 0.9, 0.0, 0.0, 0.0, 0.0])
    assert robot.ground_clearance(q) < 0.0
    assert not robot.is_valid(q)


@pytest.mark.parametrize("name", ["folded", "outstretched", "side"])
def test_presets_are_valid(robot, name):
    q = preset(name)
    assert robot.is_valid(q)
    assert robot.self_collisions(q) == []
    assert robot.ground_clearance(q) > robot.ground_margin


def test_mesh_pieces_are_convex_hulls_of_the_meshes(robot):
    import trimesh

    for obj, piece in zip(robot.collision_model.geometryObjects, robot.pieces, strict=True):
        if obj.meshPath.endswith(".stl"):
            mesh = trimesh.load_mesh(obj.meshPath, process=False)
            hull = mesh.convex_hull
            np.testing.assert_allclose(piece.vertices.max(axis=0), hull.vertices.max(axis=0))
            np.testing.assert_allclose(piece.vertices.min(axis=0), hull.vertices.min(axis=0))
            assert obj.geometry.num_points == len(piece.vertices)


def test_placements_follow_pinocchio_forward_kinematics(robot):
    q = np.array([0.3, -1.0, 1.2, 0.4, -0.5, 2.0])
    rotations, translations = robot.placements(q)
    data = robot.model.createData()
    gdata = robot.collision_model.createData()
    pin.updateGeometryPlacements(robot.model, data, robot.collision_model, gdata, q)
    for k, placement in enumerate(gdata.oMg):
        np.testing.assert_allclose(rotations[k], placement.rotation, atol=1e-12)
        np.testing.assert_allclose(translations[k], placement.translation, atol=1e-12)
