"""The whole-robot URDF: shipped file in step with its sources, and two libraries agreeing on it."""

import numpy as np
import pinocchio as pin
import yourdfpy

from npfield_wb.footprint.compose import ARM_PREFIX, ArmMount, whole_body_description
from npfield_wb.resources import example_robot_data_share, robots_dir


def _package_handler(name: str) -> str:
    prefix = "package://"
    return (
        str(example_robot_data_share() / name[len(prefix) :]) if name.startswith(prefix) else name
    )


def test_shipped_urdf_is_the_composition_of_its_sources():
    urdf, srdf = whole_body_description()
    assert (robots_dir() / "husky_ur5.urdf").read_text() == urdf
    assert (robots_dir() / "husky_ur5.srdf").read_text() == srdf


def test_arm_links_are_prefixed_and_mounted_on_the_top_plate(robot):
    names = [f.name for f in robot.model.frames]
    assert "base_link" in names and ARM_PREFIX + "base_link" in names
    assert ArmMount().parent_link in names
    assert all(n.startswith(ARM_PREFIX) for n in robot.joint_names)
    assert robot.nq == 6


def test_pinocchio_and_yourdfpy_forward_kinematics_agree(robot):
    urdf = yourdfpy.URDF.load(
        str(robots_dir() / "husky_ur5.urdf"),
        filename_handler=_package_handler,
        load_meshes=False,
        load_collision_meshes=False,
    )
    assert list(urdf.actuated_joint_names) == list(robot.joint_names)
    model, data = robot.model, robot.model.createData()
    links = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    assert len(links) >= 18
    rng = np.random.default_rng(7)
    for _ in range(20):
        q = rng.uniform(robot.lower, robot.upper)
        pin.framesForwardKinematics(model, data, q)
        urdf.update_cfg(q)
        for link in links:
            expected = urdf.get_transform(link, "base_footprint")
            got = data.oMf[model.getFrameId(link)].homogeneous
            np.testing.assert_allclose(got, expected, atol=1e-9, err_msg=link)


def test_arm_base_height_matches_the_published_mount(robot):
    data = robot.model.createData()
    pin.framesForwardKinematics(robot.model, data, np.zeros(6))
    base = data.oMf[robot.model.getFrameId(ARM_PREFIX + "base_link")].translation
    # 0.13228 (base_link) + 0.245 (top plate) + 0.0065 (mount)
    np.testing.assert_allclose(base, [0.0812 + 0.3058, 0.0, 0.38378], atol=1e-9)
