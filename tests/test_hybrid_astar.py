"""The SE(2) global planner on small known grids, and its conservative collision check."""

import math

import numpy as np
import pytest

from npfield_wb.bench.sampling_planners import densify
from npfield_wb.footprint import WholeBodyRobot, preset
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.hybrid_astar import HybridAStar
from npfield_wb.planning.motion_primitives import REVERSE, diff_drive_primitives
from npfield_wb.planning.se2_collision import FootprintCollisionChecker
from npfield_wb.planning.search_config import HybridAStarConfig
from npfield_wb.se2 import wrap_angle


@pytest.fixture(scope="module")
def robot():
    return WholeBodyRobot()


def walled(width_cells: int, height_cells: int) -> np.ndarray:
    occ = np.zeros((height_cells, width_cells), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


def door_map(door_m: float) -> OccupancyGrid:
    """A 6 x 4 m room split by a wall at x = 3.0-3.2 m with a door from y = 1.6 m up."""
    occ = walled(60, 40)
    occ[:, 30:32] = True
    occ[16 : 16 + round(door_m / 0.1), 30:32] = False
    return OccupancyGrid(occ, 0.1, name=f"door {door_m} m")


def exact_along(checker, path):
    return checker.clearance(path.poses)


def test_a_narrow_door_is_passed_aligned_with_it(robot):
    # 0.9 m: the folded Husky (0.67 m wide, 0.99 m long) passes only nearly square to the door.
    checker = FootprintCollisionChecker(robot, door_map(0.9), preset("folded"))
    start, goal = np.array([1.5, 2.05, math.pi / 2]), np.array([4.5, 2.05, 0.0])
    path = HybridAStar(checker).plan(start, goal)
    assert path.found
    in_door = path.poses[np.abs(path.poses[:, 0] - 3.1) < 0.05]
    assert len(in_door) > 0
    # Within about 15 degrees of the door's axis (x) while in it.
    assert np.all(np.abs(wrap_angle(in_door[:, 2])) < math.radians(16))
    assert exact_along(checker, path).min() >= checker.config.margin_m


def test_goal_heading_is_reached(robot):
    checker = FootprintCollisionChecker(robot, door_map(1.2), preset("folded"))
    goal = np.array([4.6, 2.4, -2.0])
    path = HybridAStar(checker).plan(np.array([1.2, 1.5, 0.3]), goal)
    assert path.found
    end = path.poses[-1]
    assert np.hypot(*(end[:2] - goal[:2])) <= 0.1
    assert abs(wrap_angle(end[2] - goal[2])) <= 0.15


def test_a_dead_end_is_left_in_reverse(robot):
    # A 0.9 m corridor closed at its east end: the robot, facing the dead end, cannot turn in
    # it (the base sweeps a circle of about 1.2 m), so it backs out.
    occ = np.ones((40, 60), dtype=bool)
    occ[1:-1, 1:20] = False  # an open area in the west
    occ[16:25, 20:50] = False  # the corridor, rows 16-24 (0.9 m)
    grid = OccupancyGrid(occ, 0.1, name="dead end")
    checker = FootprintCollisionChecker(robot, grid, preset("folded"))
    path = HybridAStar(checker).plan(np.array([4.0, 2.05, 0.0]), np.array([1.0, 2.05, 0.0]))
    assert path.found
    assert np.any(path.direction == REVERSE)
    assert exact_along(checker, path).min() >= checker.config.margin_m


def test_a_passage_too_narrow_at_every_heading_has_no_path(robot):
    # Two 1.6 x 2 m rooms joined by a 0.5 m door: the search runs out of poses to expand.
    occ = walled(36, 22)
    occ[:, 17:19] = True
    occ[8:13, 17:19] = False
    checker = FootprintCollisionChecker(robot, OccupancyGrid(occ, 0.1), preset("folded"))
    path = HybridAStar(checker).plan(np.array([0.9, 1.1, 0.0]), np.array([2.7, 1.1, 0.0]))
    assert path.outcome == "no_path"
    assert len(path.poses) == 0


def test_a_door_in_a_one_cell_wall_too_narrow_at_every_heading_has_no_path_at_once(robot):
    # As above, in a wall one cell thick: no cell's SDF is below -5 cm there, so the least SDF
    # under the footprint alone calls every pose across the wall possibly clear, and the
    # search spent its budget. The wall inside the footprint closes it before any expansion.
    occ = walled(36, 22)
    occ[:, 17] = True
    occ[8:11, 17] = False  # a 0.3 m door
    checker = FootprintCollisionChecker(robot, OccupancyGrid(occ, 0.1), preset("folded"))
    path = HybridAStar(checker).plan(np.array([0.9, 1.1, 0.0]), np.array([2.7, 1.1, 0.0]))
    assert path.outcome == "no_path"
    assert path.expansions == 0


@pytest.mark.parametrize("arm", ["folded", "side"])
def test_poses_refused_for_an_obstacle_inside_the_footprint_penetrate_it(robot, arm):
    # Adversarial: the bins the inside table marks, at their cell corners and heading-bin
    # edges, on a map of one-cell walls and a single blocked cell.
    rng = np.random.default_rng(5)
    occ = walled(40, 40)
    occ[20, 5:35] = True
    occ[5:15, 12] = True
    occ[30, 30] = True
    checker = FootprintCollisionChecker(robot, OccupancyGrid(occ, 0.1), preset(arm))
    t, a = checker.table, checker.config.headings
    k, row, col = np.nonzero(checker.inside)
    # Only those the least SDF's bound alone does not refuse.
    beyond = checker.table.distance[k, row, col] + checker.upper_m >= checker.config.margin_m
    pick = rng.choice(np.flatnonzero(beyond), size=1500, replace=False)
    corner = rng.choice([-0.4999, 0.4999], size=(len(pick), 2))
    edge = rng.choice([-0.4999, 0.4999], size=len(pick))
    poses = np.column_stack(
        [
            t.x0 + (col[pick] + corner[:, 0]) * t.resolution,
            t.y0 + (row[pick] + corner[:, 1]) * t.resolution,
            t.headings[k[pick]] + edge * 2 * np.pi / a,
        ]
    )
    assert checker.clearance(poses).max() < 0.0
    assert not checker.valid(poses).any()


def test_no_accepted_pose_is_closer_than_the_margin(robot):
    # Adversarial poses: at cell corners and between heading bins, from inside the obstacle
    # to well clear of it, for a thin-armed pose.
    rng = np.random.default_rng(3)
    occ = walled(40, 40)
    occ[18:22, 10:12] = True  # a 0.4 x 0.2 m block
    occ[5, 25:35] = True  # a one-cell wall
    grid = OccupancyGrid(occ, 0.1)
    checker = FootprintCollisionChecker(robot, grid, preset("side"))
    res, a = 0.1, checker.config.headings
    corners = rng.integers(8, 32, size=(3000, 2)) * res  # cell corners
    poses = np.column_stack(
        [
            corners + rng.choice([0.0, res / 2], size=(3000, 2)),
            -np.pi + (rng.integers(0, a, 3000) + rng.choice([0.5, 0.25], 3000)) * 2 * np.pi / a,
        ]
    )
    accepted = checker.valid(poses)
    exact = checker.clearance(poses)
    margin = checker.config.margin_m
    assert accepted.sum() > 100 and (~accepted).sum() > 100
    assert exact[accepted].min() >= margin
    # The check is not merely the table: some accepted poses lie within 5 cm of the margin.
    assert np.any(exact[accepted] < margin + 0.05)


def test_every_verdict_is_the_exact_distances_whatever_distances_are_kept(robot):
    # The same adversarial poses checked twice: by a checker that has kept no exact distance
    # and by one that has kept thousands near them (each deciding the poses around it).
    # Both give every pose the exact distance's verdict, refusals included.
    rng = np.random.default_rng(11)
    occ = walled(40, 40)
    occ[18:22, 10:12] = True
    grid = OccupancyGrid(occ, 0.1)
    poses = np.column_stack([rng.uniform(0.6, 3.4, (2000, 2)), rng.uniform(-np.pi, np.pi, 2000)])
    fresh = FootprintCollisionChecker(robot, grid, preset("side"))
    first = fresh.valid(poses)
    calls = fresh.exact_calls
    again = fresh.valid(poses[::-1])[::-1]  # now decided by what the first pass kept
    margin = fresh.config.margin_m
    truth = fresh.clearance(poses) >= margin
    assert np.array_equal(first, truth) and np.array_equal(again, truth)
    assert truth.sum() > 100 and (~truth).sum() > 100
    assert calls > 100 and fresh.exact_calls == calls  # the second pass needed no Coal


def test_a_search_out_of_budget_says_which_limit_ended_it(robot):
    checker = FootprintCollisionChecker(robot, door_map(0.9), preset("folded"))
    start, goal = np.array([1.0, 2.0, 0.0]), np.array([5.0, 2.0, 0.0])
    assert HybridAStar(checker).plan(start, goal).found
    short = HybridAStar(checker, HybridAStarConfig(max_expansions=3)).plan(start, goal)
    assert (short.outcome, short.limit, short.expansions) == ("budget", "expansions", 4)
    late = HybridAStar(checker).plan(start, goal, budget_s=1e-9)
    assert (late.outcome, late.limit) == ("budget", "time")
    # The clock is read at the first pop: nothing was expanded.
    assert late.expansions == 1


def test_a_motion_into_a_wall_is_refused_at_its_closest_pose_first(robot):
    # Straight at the wall below the door: the table decides none of these poses; the first
    # is clear by the exact distance, the last, the closest by the table, is not.
    checker = FootprintCollisionChecker(robot, door_map(0.9), preset("folded"))
    xs = np.arange(2.20, 2.51, 0.02)
    poses = np.column_stack([xs, np.full_like(xs, 0.8), np.zeros_like(xs)])
    refused, settled, table = checker.screen(poses, np.arange(len(poses)))
    assert not refused.any() and not settled.any()
    assert np.flatnonzero(table == table.min()).tolist() == [len(poses) - 1]
    exact = checker.clearance(poses)
    margin = checker.config.margin_m + checker.motion_slack_m
    assert exact[0] >= margin and exact[-1] < margin
    calls = checker.exact_calls
    assert not checker.confirm(poses)
    # One exact distance, the last pose's: in their order, the first pose's would come first.
    assert checker.exact_calls == calls + 1
    clear = poses[exact >= margin]
    assert len(clear) > 5 and checker.confirm(clear)


def test_primitives_end_where_their_samples_end_and_reverse_backs_up():
    prims = diff_drive_primitives(0.2, math.radians(15), math.radians(15), 0.02, 0.02)
    for p in prims:
        steps = np.diff(np.vstack([np.zeros(3), p.samples]), axis=0)
        assert np.all(np.hypot(steps[:, 0], steps[:, 1]) <= 0.02 + 1e-9)
        assert np.all(np.abs(steps[:, 2]) <= 0.02 + 1e-9)
    reverse = [p for p in prims if p.direction == REVERSE]
    assert all(p.end[0] < 0 for p in reverse)


def test_a_start_inside_a_motions_margin_is_left(robot):
    # The robot stopped alongside a 1.5 m block, clear of it by the margin but not by a
    # motion's margin (the margin plus half a step's worth of motion). Every turn brings a
    # corner closer, and driving on stays as close until the block ends: the usual check
    # refuses every motion from there, so the search checks its way out finely instead.
    occ = walled(50, 30)
    occ[8:10, 10:25] = True  # x 1.0-2.5 m, y 0.8-1.0 m
    checker = FootprintCollisionChecker(robot, OccupancyGrid(occ, 0.1), preset("folded"))
    margin, slack = checker.config.margin_m, checker.motion_slack_m
    low, high = 1.2, 2.0  # the start's y, bisected to half a slack beyond the margin
    for _ in range(40):
        y = (low + high) / 2
        d = checker.clearance(np.array([[2.2, y, 0.0]]))[0]
        low, high = (y, high) if d < margin + slack / 2 else (low, y)
    start = np.array([2.2, high, 0.0])
    assert margin <= checker.clearance(start[None])[0] < margin + slack
    assert not checker.valid(start[None], motion=True)[0]
    path = HybridAStar(checker).plan(start, np.array([4.0, 0.6, 0.0]))
    assert path.found
    # Every pose between the path's samples too, every millimetre and milliradian.
    assert checker.clearance(densify(path.poses, 1e-3, 1e-3)).min() >= margin


@pytest.mark.parametrize(
    "change,needle",
    [
        # Before: a negative rotation or clearance cost let the relaxed problem's Dijkstra
        # take gigabytes and abort the process (std::bad_alloc).
        ({"rotation_cost_m": -1.0}, "must be finite numbers >= 0, got rotation_cost_m=-1.0"),
        ({"clearance_m": -1.0}, "must be finite numbers >= 0, got clearance_m=-1.0"),
        ({"change_penalty_m": -5.0}, "change_penalty_m"),  # before: a path of cost -30
        ({"reverse_penalty": math.nan}, "reverse_penalty must be at least 1"),
        ({"analytic_every": 0}, "analytic_every must be a positive integer"),  # ZeroDivision
        ({"heading_bins": math.nan}, "heading_bins must be a positive integer"),
        ({"max_expansions": 2.5}, "max_expansions must be a positive integer"),
    ],
)
def test_search_settings_that_would_break_the_search_are_refused(change, needle):
    from dataclasses import replace

    from npfield_wb import InputError
    from npfield_wb.planning.search_config import HybridAStarConfig

    with pytest.raises(InputError, match=needle):
        replace(HybridAStarConfig(), **change)


def test_a_nan_inflation_or_start_is_refused_not_planned_through_a_wall(robot):
    from npfield_wb import InputError
    from npfield_wb.planning.global_path import GlobalPathConfig, plan_global_path
    from npfield_wb.planning.theta_star import theta_star

    blocked = np.zeros((60, 60), dtype=bool)
    blocked[:, 29:31] = True  # a wall at x 2.9 to 3.1 m
    grid = OccupancyGrid(blocked, 0.1)
    with pytest.raises(InputError, match="inflation_m and margin_m must be finite"):
        GlobalPathConfig(planner="theta_star", inflation_m=math.nan)
    # Before: every cell counted free, and the path went straight through the wall.
    with pytest.raises(InputError, match="inflation radius must be a finite number"):
        theta_star(grid, (1.5, 4.5), (4.5, 4.5), math.nan)
    config = GlobalPathConfig(planner="theta_star")
    with pytest.raises(InputError, match="the start must be two finite numbers"):
        plan_global_path(
            grid, robot, (math.nan, 4.5, 0), (4.5, 4.5, 0), preset("folded")[None], config
        )
    assert theta_star(grid, (1.5, 4.5), (4.5, 4.5), 0.3) is None  # the wall closes the map
