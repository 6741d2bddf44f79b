"""The shared pieces: SE(2) transforms, numeric CSV files, per-configuration grouping."""

import math

import numpy as np
import pinocchio as pin
import pytest

from npfield_wb.csv_files import read_numeric_csv
from npfield_wb.errors import InputError
from npfield_wb.footprint.configurations import PerConfiguration, group_by_configuration
from npfield_wb.se2 import homogeneous, rotation, transform_points, wrap_angle


def test_transform_points_agrees_with_pinocchio_se3():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(5, 2))
    poses = rng.uniform(-3, 3, size=(4, 3))
    many = transform_points(points, poses)
    assert many.shape == (4, 5, 2)
    for k, (x, y, theta) in enumerate(poses):
        placement = pin.SE3(pin.utils.rpyToMatrix(0, 0, theta), np.array([x, y, 0.0]))
        expected = [placement.act(np.array([px, py, 0.0]))[:2] for px, py in points]
        np.testing.assert_allclose(many[k], expected, atol=1e-12)
        np.testing.assert_allclose(transform_points(points, poses[k]), expected, atol=1e-12)
        np.testing.assert_allclose(homogeneous(poses[k]), placement.homogeneous, atol=1e-12)
    assert rotation(np.zeros(3)).shape == (3, 2, 2)


def test_wrap_angle_lands_in_the_half_open_turn():
    angles = np.array([-7.0, -math.pi, 0.0, math.pi, 7.0])
    wrapped = wrap_angle(angles)
    assert np.all((wrapped >= -math.pi) & (wrapped < math.pi))
    np.testing.assert_allclose(np.cos(wrapped), np.cos(angles), atol=1e-12)
    # One number takes the scalar path: the same bits as the array's, as a Python float.
    many = np.r_[angles, np.random.default_rng(3).uniform(-40.0, 40.0, 2000), -0.0, 2 * math.pi]
    one_by_one = [wrap_angle(float(a)) for a in many] + [wrap_angle(a) for a in many]
    assert all(type(v) is float for v in one_by_one)
    np.testing.assert_array_equal(np.array(one_by_one), np.tile(wrap_angle(many), 2))


@pytest.mark.parametrize(
    "text,needle",
    [
        ("a,b\n1,2\n", "the header must be 'x,y'"),
        ("x,y\n", "no rows under the header"),
        ("x,y\n1,2\n3\n", "row 2 has 1 values, not 2"),
        ("x,y\n1,zz\n", "row 1 has a value that is not a number"),
        ("x,y\n1,inf\n", "row 1 has a non-finite y"),
    ],
)
def test_numeric_csv_names_the_problem(tmp_path, text, needle):
    path = tmp_path / "t.csv"
    path.write_text(text)
    with pytest.raises(InputError, match=needle):
        read_numeric_csv(path, "table", columns=("x", "y"))


def test_numeric_csv_reads_files_and_refuses_folders(tmp_path):
    path = tmp_path / "t.csv"
    path.write_text("x,y,z\n1,2,3\n\n4,5,inf\n")
    header, data = read_numeric_csv(path, "table", required=("x", "y"), finite=False)
    assert header == ["x", "y", "z"] and data.shape == (2, 3) and np.isinf(data[1, 2])
    with pytest.raises(InputError, match="is a folder"):
        read_numeric_csv(tmp_path, "table")
    with pytest.raises(InputError, match="misses the column 'w'"):
        read_numeric_csv(path, "table", required=("w",))


def test_grouping_and_caching_by_configuration():
    a, b = np.zeros(6), np.full(6, 0.5)
    arm = np.stack([a, b, a, b, b])
    groups = {tuple(q): rows.tolist() for q, rows in group_by_configuration(arm)}
    assert groups == {tuple(a): [0, 2], tuple(b): [1, 3, 4]}
    calls = []
    cache = PerConfiguration(lambda q: calls.append(q.copy()) or float(q.sum()))
    assert [cache(q) for q in arm] == [0.0, 3.0, 0.0, 3.0, 3.0]
    assert len(calls) == 2 and len(cache) == 2 and cache.values() == [0.0, 3.0]
