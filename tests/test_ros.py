"""ROS-shaped adapters: OccupancyGrid messages, footprint polygons for Nav2, Twist commands."""

import subprocess
import sys
from types import SimpleNamespace

import numpy as np
import pytest
import shapely
from PIL import Image

from npfield_wb.errors import InputError
from npfield_wb.footprint import preset, sample_arm_configurations
from npfield_wb.maps.map_server import load_map_server
from npfield_wb.ros.footprint_polygon import (
    footprint_points,
    nav2_footprint,
    parse_nav2_footprint,
    polygon_message,
)
from npfield_wb.ros.occupancy_grid import grid_from_message, message_from_grid
from npfield_wb.ros.twist import twist_message


def write_map_server_map(folder):
    """A 7 x 5 image (black walls, white free, grey unknown) with its YAML."""
    rng = np.random.default_rng(0)
    shades = rng.choice([0, 254, 205], size=(5, 7), p=[0.3, 0.5, 0.2]).astype(np.uint8)
    Image.fromarray(shades, mode="L").save(folder / "map.pgm")
    (folder / "map.yaml").write_text(
        "image: map.pgm\nresolution: 0.05\norigin: [-1.5, 2.25, 0.0]\nnegate: 0\n"
        "occupied_thresh: 0.65\nfree_thresh: 0.196\n"
    )
    return shades


def map_server_message(shades, resolution, origin, as_objects=False):
    """The message map_server publishes for an image: trinary, bottom image row first."""
    p = (255.0 - shades) / 255.0
    data = np.where(p >= 0.65, 100, np.where(p <= 0.196, 0, -1))[::-1]
    info = {
        "width": shades.shape[1],
        "height": shades.shape[0],
        "resolution": resolution,
        "origin": {
            "position": {"x": origin[0], "y": origin[1], "z": 0.0},
            "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
        },
    }
    message = {"info": info, "data": data.ravel().tolist()}
    if as_objects:  # as rclpy messages: fields are attributes
        pose = info["origin"]
        info = SimpleNamespace(
            **{
                **info,
                "origin": SimpleNamespace(
                    position=SimpleNamespace(**pose["position"]),
                    orientation=SimpleNamespace(**pose["orientation"]),
                ),
            }
        )
        message = SimpleNamespace(info=info, data=message["data"])
    return message


@pytest.mark.parametrize("as_objects", [False, True])
def test_an_occupancy_grid_message_gives_the_map_server_loaders_grid(tmp_path, as_objects):
    shades = write_map_server_map(tmp_path)
    loaded = load_map_server(tmp_path / "map.yaml")
    message = map_server_message(shades, 0.05, (-1.5, 2.25), as_objects)
    grid = grid_from_message(message, free_thresh=0.196)
    assert np.array_equal(grid.occupied, loaded.occupied)
    assert np.array_equal(grid.unknown, loaded.unknown)
    assert np.array_equal(grid.blocked, loaded.blocked)
    assert grid.resolution == loaded.resolution and np.allclose(grid.origin, loaded.origin)
    # And back: the grid's own message gives the same grid again.
    again = grid_from_message(message_from_grid(loaded))
    assert np.array_equal(again.occupied, loaded.occupied)
    assert np.array_equal(again.unknown, loaded.unknown)


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"data": [0] * 34}, "need 35 values"),
        ({"data": [0] * 34 + [101]}, "must be -1"),
        ({"yaw": 0.3}, "rotated"),
    ],
)
def test_bad_occupancy_messages_are_named(change, needle):
    message = map_server_message(np.full((5, 7), 254, np.uint8), 0.05, (0.0, 0.0))
    if "data" in change:
        message["data"] = change["data"]
    if "yaw" in change:
        half = change["yaw"] / 2
        message["info"]["origin"]["orientation"] = {
            "x": 0.0,
            "y": 0.0,
            "z": float(np.sin(half)),
            "w": float(np.cos(half)),
        }
    with pytest.raises(InputError, match=needle):
        grid_from_message(message)
    with pytest.raises(InputError, match="free_thresh"):
        grid_from_message(message, occupied_thresh=0.2, free_thresh=0.3)


def test_the_nav2_footprint_parses_back_to_the_polygon(robot):
    for q in [preset("folded"), preset("side"), *sample_arm_configurations(robot, 4, 5)]:
        for convex in (True, False):
            try:
                points = footprint_points(robot, q, convex=convex)
            except InputError:
                assert not convex  # an arm piece apart from the base: no single outline
                continue
            parsed = parse_nav2_footprint(nav2_footprint(points))
            assert np.allclose(parsed, points, atol=5e-5)
            outline = shapely.Polygon(points)
            footprint = robot.footprint(q).polygon
            assert outline.is_valid
            # The outline is the footprint's (its hull when convex).
            target = footprint.convex_hull if convex else footprint
            assert outline.symmetric_difference(target).area < 1e-6
        message = polygon_message(points)
        assert len(message["points"]) == len(points) and message["points"][0]["z"] == 0.0


def test_a_simplified_padded_footprint_still_covers_the_robot(robot):
    q = preset("side")
    hull = robot.footprint(q).polygon.convex_hull
    few = footprint_points(robot, q, max_vertices=5)
    assert len(few) <= 5
    assert shapely.Polygon(few).buffer(1e-9).covers(hull)
    padded = shapely.Polygon(footprint_points(robot, q, padding_m=0.05))
    assert padded.covers(hull.buffer(0.049))
    with pytest.raises(InputError, match="at least 3 vertices"):
        footprint_points(robot, q, max_vertices=2)
    with pytest.raises(InputError, match="list of at least 3"):
        parse_nav2_footprint("[[0.1, 0.2], [0.3]]")


def test_twist_messages():
    assert twist_message(0.4, -0.2) == {
        "linear": {"x": 0.4, "y": 0.0, "z": 0.0},
        "angular": {"x": 0.0, "y": 0.0, "z": -0.2},
    }
    with pytest.raises(InputError, match="finite"):
        twist_message(float("nan"), 0.0)


def test_footprint_cli_prints_the_nav2_parameter():
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "npfield_wb",
            "footprint",
            "--pose",
            "side",
            "--nav2",
            "--vertices",
            "6",
            "--padding",
            "0.02",
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stderr
    points = parse_nav2_footprint(result.stdout.strip())
    assert 3 <= len(points) <= 6


def test_the_example_node_imports_without_ros_and_reads_joint_states(robot):
    from npfield_wb.ros.node import arm_from_joint_state, yaw_of

    loaded = subprocess.run(
        [sys.executable, "-c", "import sys, npfield_wb.ros.node; print('rclpy' in sys.modules)"],
        capture_output=True,
        text=True,
    )
    assert loaded.returncode == 0 and loaded.stdout.strip() == "False"
    names = ["finger", *robot.joint_names[::-1]]  # any order, other joints beside
    q = np.array([0.1, -1.2, 1.5, 0.3, -0.4, 0.5])
    np.testing.assert_array_equal(arm_from_joint_state(names, [9.0, *q[::-1]]), q)
    assert arm_from_joint_state(names[:4], [0.0] * 4) is None
    half = SimpleNamespace(x=0.0, y=0.0, z=np.sin(0.4), w=np.cos(0.4))
    assert yaw_of(half) == pytest.approx(0.8)


def test_occupancy_values_out_of_range_are_refused_before_they_wrap():
    from npfield_wb.maps import OccupancyGrid

    message = message_from_grid(OccupancyGrid(np.zeros((3, 4), dtype=bool), 0.1))
    # Before: cast to int16 first, 65536 became 0 (free) and passed the range check.
    for bad in (np.full(12, 65536), np.full(12, np.nan), np.full(12, 50.5)):
        message["data"] = list(bad)
        with pytest.raises(InputError, match="data values must be -1"):
            grid_from_message(message)
    message["data"] = [100] * 12
    assert grid_from_message(message).occupied.all()
