"""Vehicle models against closed-form motion; Theta* on small known grids; Bench-MR metrics."""

import itertools

import casadi as ca
import numpy as np
import pytest

from npfield_wb import InputError, NoPathError
from npfield_wb.maps import OccupancyGrid
from npfield_wb.mpc.dynamics import Bicycle, DiffDrive, rk4_function, simulate
from npfield_wb.planning.path_metrics import angle_over_length, path_length, smoothness
from npfield_wb.planning.theta_star import inflate, line_of_sight, plan_cells, theta_star


def arc(x0, y0, th0, v, omega, t):
    return np.array(
        [
            x0 + v / omega * (np.sin(th0 + omega * t) - np.sin(th0)),
            y0 - v / omega * (np.cos(th0 + omega * t) - np.cos(th0)),
            v,
            th0 + omega * t,
        ]
    )


def test_diff_drive_follows_a_circle():
    start = np.array([1.0, -2.0, 0.8, 0.3])
    states = simulate(DiffDrive(), start, np.tile([0.0, 0.5], (30, 1)), dt=0.1)
    np.testing.assert_allclose(states[-1], arc(1.0, -2.0, 0.3, 0.8, 0.5, 3.0), atol=1e-6)


def test_diff_drive_accelerates_along_a_line():
    states = simulate(
        DiffDrive(), np.array([0.0, 0.0, 0.2, np.pi / 4]), np.tile([0.5, 0.0], (20, 1)), 0.1
    )
    t = 2.0
    s = 0.2 * t + 0.5 * 0.5 * t**2
    np.testing.assert_allclose(
        states[-1], [s / np.sqrt(2), s / np.sqrt(2), 0.2 + 0.5 * t, np.pi / 4], atol=1e-9
    )


def test_bicycle_with_constant_steering_turns_at_v_tan_delta_over_l():
    model = Bicycle(wheelbase=0.512)
    delta = 0.3
    omega = 0.6 * np.tan(delta) / 0.512
    states = simulate(model, np.array([0.0, 0.0, 0.6, 0.0]), np.tile([0.0, delta], (25, 1)), 0.1)
    np.testing.assert_allclose(states[-1], arc(0.0, 0.0, 0.0, 0.6, omega, 2.5), atol=1e-5)


def test_casadi_step_matches_the_numpy_simulation():
    for model in (DiffDrive(), Bicycle()):
        f = rk4_function(model, 0.1)
        x = np.array([0.5, 0.2, 0.7, -0.4])
        u = np.array([0.3, 0.2])
        np.testing.assert_allclose(
            np.asarray(f(x, u)).ravel(), simulate(model, x, u[None], 0.1)[-1], atol=1e-12
        )
        assert isinstance(f(ca.SX.sym("x", 4), ca.SX.sym("u", 2)), ca.SX)


def grid_from(rows):
    # Printed like a picture: first string is the top row.
    blocked = np.array([[c == "#" for c in row] for row in rows[::-1]])
    return OccupancyGrid(blocked, 1.0)


def test_line_of_sight():
    grid = grid_from([".....", "..#..", "....."])
    assert line_of_sight(grid.blocked, (0, 0), (0, 4))
    assert not line_of_sight(grid.blocked, (2, 0), (0, 4))  # through the obstacle's centre
    assert not line_of_sight(grid.blocked, (1, 0), (1, 4))
    # Grazing a blocked cell's corner counts as blocked.
    assert not line_of_sight(grid.blocked, (0, 1), (2, 3))


def test_theta_star_is_straight_in_free_space_and_shorter_than_a_star():
    free = OccupancyGrid(np.zeros((10, 10), dtype=bool), 1.0)
    path = theta_star(free, (0.5, 0.5), (9.5, 6.5))
    assert len(path) == 2 and path_length(path) == pytest.approx(np.hypot(9, 6))
    wall = np.zeros((12, 12), dtype=bool)
    wall[2:10, 6] = True
    grid = OccupancyGrid(wall, 1.0)
    cells_theta = plan_cells(grid.blocked, (5, 1), (5, 10), any_angle=True)
    cells_a = plan_cells(grid.blocked, (5, 1), (5, 10), any_angle=False)

    def length(cells):
        return path_length(np.array(cells, dtype=float))

    assert length(cells_theta) < length(cells_a) - 0.3
    for a, b in itertools.pairwise(cells_theta):
        assert line_of_sight(grid.blocked, a, b)
    # Below the wall's end through the free cell (1, 6): two straight legs between cell centres.
    assert length(cells_theta) == pytest.approx(np.hypot(4, 5) + np.hypot(4, 4), abs=1e-9)


def test_theta_star_reports_no_path_and_bad_endpoints():
    wall = np.zeros((6, 6), dtype=bool)
    wall[:, 3] = True
    grid = OccupancyGrid(wall, 1.0)
    assert theta_star(grid, (0.5, 0.5), (5.5, 0.5)) is None
    with pytest.raises(NoPathError, match="start lies in an obstacle"):
        theta_star(grid, (3.5, 0.5), (5.5, 0.5))
    with pytest.raises(InputError, match="goal lies outside") as outside:
        theta_star(grid, (0.5, 0.5), (9.5, 0.5))
    assert not isinstance(outside.value, NoPathError)  # a bad input, not a closed map


def test_inflation_by_a_radius():
    blocked = np.zeros((7, 7), dtype=bool)
    blocked[3, 3] = True
    inflated = inflate(OccupancyGrid(blocked, 0.5), 1.0)
    assert inflated[3, 1] and inflated[3, 5] and not inflated[3, 0]
    assert inflated[2, 2] and not inflated[1, 1]  # diagonal: 1.41 m > 1.0 m


def test_bench_mr_metrics_on_known_paths():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.5, 0.0]])
    assert smoothness(line) == 0.0 and angle_over_length(line) == 0.0
    assert path_length(line) == 2.5
    corner = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    assert smoothness(corner) == pytest.approx((2 * (np.pi - np.pi / 2) / 2) ** 2)
    assert angle_over_length(corner) == pytest.approx((np.pi / 2) / 2)
    zigzag = np.array([[0, 0], [1, 1], [2, 0], [3, 1]], dtype=float)
    assert angle_over_length(zigzag) == pytest.approx(2 * (np.pi / 2) / (3 * np.sqrt(2)))
    # Repeated points (a robot standing still) do not count as turns.
    assert smoothness(np.array([[0, 0], [1, 0], [1, 0], [2, 0]], dtype=float)) == 0.0
