from dataclasses import replace

import numpy as np
import pytest

from npfield_wb import InputError, NoPathError
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.maps.sdf import signed_distance_field
from npfield_wb.planning.global_path import GlobalPathConfig, lateral_span, plan_global_path
from npfield_wb.planning.path_centring import centre_path, shift_sideways
from npfield_wb.planning.path_metrics import resample
from npfield_wb.planning.se2_collision import FootprintCollisionChecker
from npfield_wb.planning.theta_star import inflate, theta_star


def _walled(height, width):
    blocked = np.zeros((height, width), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    return blocked


def _sdf_at(grid, points):
    sdf = signed_distance_field(grid)
    rows, cols = grid.cell_of(points)
    return sdf[rows, cols]


def _l_corridor():
    # An L-shaped corridor 1.6 m wide: along the bottom, then up the right.
    blocked = np.ones((80, 80), dtype=bool)
    blocked[4:20, 4:76] = False
    blocked[4:76, 60:76] = False
    return OccupancyGrid(blocked, 0.1)


def test_centring_moves_the_shortest_path_off_the_inner_corner():
    grid = _l_corridor()
    start, goal = np.array([1.0, 1.2]), np.array([6.8, 7.0])
    path = theta_star(grid, start, goal, 0.35)
    centred = centre_path(grid, path, 0.35)
    np.testing.assert_allclose(centred[0], start)
    np.testing.assert_allclose(centred[-1], goal)
    # Theta* grazes the inflated inner corner; the band keeps well off it.
    dense = resample(path, 0.05)
    assert _sdf_at(grid, dense).min() < 0.45
    band = resample(centred, 0.05)
    inner = (np.linalg.norm(band - start, axis=1) > 0.7) & (
        np.linalg.norm(band - goal, axis=1) > 0.7
    )
    assert _sdf_at(grid, band[inner]).min() > 0.6  # the corridor's centre is at 0.75
    # Points keep their spacing (no bunching at the corner).
    steps = np.linalg.norm(np.diff(centred, axis=0), axis=1)
    assert steps.max() <= 0.1 + 1e-9 and steps.min() > 0.05


def test_centring_puts_a_straight_corridor_path_on_its_centre_line():
    blocked = np.ones((30, 100), dtype=bool)
    blocked[5:17, 2:98] = False  # free rows 5..16: centre line y = 1.1 m
    grid = OccupancyGrid(blocked, 0.1)
    path = np.array([[0.6, 0.95], [5.0, 0.9], [9.4, 1.25]])  # off-centre, inside the free band
    centred = centre_path(grid, path, 0.3)
    middle = centred[(centred[:, 0] > 2.5) & (centred[:, 0] < 7.5)]
    np.testing.assert_allclose(middle[:, 1], 1.1, atol=0.06)


def test_shift_sideways_moves_left_of_travel_and_keeps_the_ends():
    path = resample(np.array([[0.0, 0.0], [4.0, 0.0]]), 0.1)
    shifted = shift_sideways(path, 0.25, taper_m=1.0)
    np.testing.assert_allclose(shifted[[0, -1]], path[[0, -1]])
    middle = (path[:, 0] >= 1.0) & (path[:, 0] <= 3.0)
    np.testing.assert_allclose(shifted[middle, 1], 0.25)
    np.testing.assert_allclose(shifted[:, 0], path[:, 0])
    back = shift_sideways(path[::-1], 0.25, taper_m=1.0)  # travelling -x: left is -y
    np.testing.assert_allclose(back[middle[::-1], 1], -0.25)


def test_lateral_span_of_the_arm_poses(robot):
    right, left = lateral_span(robot, preset("folded")[None])
    assert right == pytest.approx(-left, abs=1e-6)
    assert 0.3 < left < 0.4  # the Husky is about 0.67 m wide
    assert lateral_span(robot, preset("outstretched")[None]) == pytest.approx((right, left))
    side_right, side_left = lateral_span(robot, preset("side")[None])
    assert side_right == pytest.approx(right) and side_left > left + 0.3
    both = lateral_span(robot, np.stack([preset("folded"), preset("side")]))
    assert both == pytest.approx((side_right, side_left))


def test_a_door_too_narrow_for_the_side_arm_is_not_planned_through(robot):
    blocked = _walled(60, 100)
    blocked[:, 50] = True
    blocked[25:35, 50] = False  # a 1.0 m door: the base (0.69 m) fits, the side arm (1.2 m) not
    grid = OccupancyGrid(blocked, 0.1)
    start, goal = (2.0, 3.0), (8.0, 3.0)
    theta = GlobalPathConfig(planner="theta_star")
    folded = plan_global_path(grid, robot, start, goal, preset("folded")[None], theta)
    assert folded.inflation_m == pytest.approx(lateral_span(robot, preset("folded")[None])[1])
    door = folded.points[np.argmin(np.abs(folded.points[:, 0] - 5.05))]
    assert door[1] == pytest.approx(3.0, abs=0.06)  # through the door's middle
    with pytest.raises(InputError, match="footprint"):
        plan_global_path(grid, robot, start, goal, preset("side")[None], theta)
    # A wider door lets the side arm through, its span centred: the base passes right of it.
    blocked = blocked.copy()
    blocked[20:40, 50] = False
    wide = OccupancyGrid(blocked, 0.1)
    side = plan_global_path(wide, robot, start, goal, preset("side")[None], theta)
    right, left = lateral_span(robot, preset("side")[None])
    assert side.lateral_offset_m == pytest.approx((left + right) / 2)
    door = side.points[np.argmin(np.abs(side.points[:, 0] - 5.05))]
    assert door[1] == pytest.approx(3.0 - side.lateral_offset_m, abs=0.08)
    plain = plan_global_path(
        wide, robot, start, goal, preset("side")[None], replace(theta, centring=None)
    )
    assert plain.points.shape[0] < 6  # Theta*'s turning points only


def test_no_path_says_whether_none_exists_or_the_budget_ran_out_first(robot):
    def door(rows, wall):
        blocked = _walled(22, 36)
        blocked[:, wall] = True
        blocked[rows, wall] = False
        return OccupancyGrid(blocked, 0.1)

    folded = preset("folded")[None]
    start, goal = (0.9, 1.1, 0.0), (2.7, 1.1, 0.0)
    wide = door(slice(6, 16), slice(17, 19))  # a 1.0 m door
    assert plan_global_path(wide, robot, start, goal, folded).se2.found
    # The same problem, out of time before the first expansion: a path may exist.
    with pytest.raises(NoPathError, match=r"within the SE\(2\) search's budget") as short:
        plan_global_path(wide, robot, start, goal, folded, GlobalPathConfig(budget_s=1e-9))
    assert "may still exist" in str(short.value)
    # Doors the footprint fits at no heading: none exists, and the messages say how it is known.
    with pytest.raises(NoPathError, match="no sequence of cells and headings") as none:
        plan_global_path(door(slice(8, 11), 17), robot, start, goal, folded)  # 0.3 m
    with pytest.raises(NoPathError, match="ran out of poses to try") as tried:
        # 0.5 m, searched by expansions alone: the outcome does not depend on the machine.
        unbounded = GlobalPathConfig(budget_s=None)
        plan_global_path(door(slice(8, 13), slice(17, 19)), robot, start, goal, folded, unbounded)
    assert "budget" not in str(none.value) + str(tried.value)
    with pytest.raises(NoPathError, match=r"goal pose \(9, 1.1\) lies off the map"):
        plan_global_path(wide, robot, start, (9.0, 1.1, 0.0), folded)
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(InputError, match="budget_s must be a positive"):
            GlobalPathConfig(budget_s=bad)


def test_se2_falls_back_to_theta_star_where_a_schedule_starts_too_close_for_its_later_arm(robot):
    # A corridor from y = 0.5 to 2.2 m: at y = 1.5 the folded base fits, the side arm
    # (reaching 0.86 m left of the base) does not.
    blocked = _walled(30, 120)
    blocked[:5, :] = blocked[22:, :] = True
    grid = OccupancyGrid(blocked, 0.1)
    start, goal = (1.2, 1.5, 0.0), (10.5, 1.1, 0.0)
    both = np.stack([preset("folded"), preset("side")])
    config = GlobalPathConfig(margin_m=0.0)  # Theta* without its extra margin, as this start needs
    path = plan_global_path(grid, robot, start, goal, both, config)
    assert path.se2 is None and path.inflation_m > 0.5  # Theta*, sized for both arms
    folded = plan_global_path(grid, robot, start, goal, preset("folded")[None], config)
    assert folded.se2 is not None and folded.se2.found  # the SE(2) search, headings and all
    with pytest.raises(InputError, match="the start pose is not clear"):
        plan_global_path(grid, robot, start, goal, preset("side")[None], config)
    strict = replace(config, theta_star_fallback=False)
    with pytest.raises(InputError, match="the start pose is not clear"):
        plan_global_path(grid, robot, start, goal, both, strict)


def test_a_start_within_theta_stars_margin_is_planned_with_the_bare_inflation(robot):
    grid = OccupancyGrid(_walled(40, 80), 0.1)
    theta = GlobalPathConfig(planner="theta_star")
    inflation = lateral_span(robot, preset("folded")[None])[1]
    # In the fifth row of cells: the one that the margin closes and the bare inflation not.
    start = (1.0, 0.45)
    assert not inflate(grid, inflation)[4, 10] and inflate(grid, inflation + theta.margin_m)[4, 10]
    path = plan_global_path(grid, robot, start, (6.0, 2.0), preset("folded")[None], theta)
    np.testing.assert_allclose(path.points[0], start)
    np.testing.assert_allclose(path.points[-1], (6.0, 2.0))


def test_the_se2_search_grows_its_window_where_the_first_has_no_path(robot, monkeypatch):
    from npfield_wb.planning import global_path

    # 40 x 40 m. A wall at x = 12 m from the bottom to y = 30 m stands between start and goal
    # 3 m apart: the only way round lies beyond the first window's box (y up to 27 m).
    occ = np.zeros((400, 400), dtype=bool)
    occ[:300, 118:122] = True
    grid = OccupancyGrid(occ, 0.1)
    start, goal = np.array([10.5, 20.0, 0.0]), np.array([13.5, 20.0, 0.0])
    searched = []
    search_on = global_path._search_on

    def recording(window, *args, **kwargs):
        path = search_on(window, *args, **kwargs)
        searched.append((window.shape, path.outcome, path.expansions))
        return path

    monkeypatch.setattr(global_path, "_search_on", recording)
    config = GlobalPathConfig().with_budget(20_000)  # expansions: load-independent
    path = plan_global_path(grid, robot, start, goal, preset("folded")[None], config).se2
    assert path.found and path.poses[:, 1].max() > 30.0
    # First the window (17 by 14 m), where the relaxed problem has no way; then the whole
    # map (a window twice as wide would hold more than a quarter of it); one budget.
    assert searched[0][:2] == ((141, 171), "no_path")
    assert [s[:2] for s in searched[1:]] == [((400, 400), "found")]
    assert path.expansions == sum(e for _, _, e in searched)
    checker = FootprintCollisionChecker(robot, grid, preset("folded"))
    assert checker.clearance(path.poses).min() >= checker.config.margin_m
    # Where the start and the goal see each other, the window is all it takes.
    searched.clear()
    near = np.array([8.0, 22.0, 1.0])
    assert plan_global_path(grid, robot, start, near, preset("folded")[None], config).se2.found
    assert len(searched) == 1 and searched[0][0][0] * searched[0][0][1] * 4 <= 400 * 400


def test_replans_with_kept_tables_find_the_paths_fresh_ones_do(robot, monkeypatch):
    from npfield_wb.planning import hybrid_astar, search_tables
    from npfield_wb.planning.search_tables import SearchTables

    # A 6 x 4 m room split by a wall with a 1.2 m door: a plan, then replans from poses along
    # it, the way a controller makes them, with and without tables kept between them.
    occ = _walled(40, 60)
    occ[:, 30:32] = True
    occ[14:26, 30:32] = False
    grid = OccupancyGrid(occ, 0.1)
    goal = np.array([4.6, 2.0, 0.0])
    config = GlobalPathConfig().with_budget(20_000)
    q = preset("side")[None]
    built = []
    checker_class = search_tables.FootprintCollisionChecker

    def counting(*args, **kwargs):
        built.append(args[2])
        return checker_class(*args, **kwargs)

    monkeypatch.setattr(search_tables, "FootprintCollisionChecker", counting)
    relaxed = []
    relaxed_class = hybrid_astar.RelaxedCostToGo

    def counting_relaxed(*args, **kwargs):
        relaxed.append(1)
        return relaxed_class(*args, **kwargs)

    monkeypatch.setattr(hybrid_astar, "RelaxedCostToGo", counting_relaxed)
    tables = SearchTables()
    start = np.array([1.2, 1.0, 0.5])
    for _ in range(3):
        fresh = plan_global_path(grid, robot, start, goal, q, config).se2
        kept = plan_global_path(grid, robot, start, goal, q, config, tables=tables).se2
        assert fresh.found and kept.found
        np.testing.assert_array_equal(kept.poses, fresh.poses)
        assert kept.expansions == fresh.expansions
        start = fresh.poses[len(fresh.poses) // 3]
    # Each fresh plan's checker and relaxed problem, and the kept ones, built at the first plan.
    assert len(built) == 3 + 1
    assert len(relaxed) == 3 + 1
    # Another map (an update) drops what was kept.
    plan_global_path(OccupancyGrid(occ.copy(), 0.1), robot, start, goal, q, config, tables=tables)
    assert len(built) == 3 + 2


def test_kept_tables_drop_the_least_recently_used_checker(robot):
    from npfield_wb.planning.search_tables import SearchTables

    grid = OccupancyGrid(_walled(30, 30), 0.1)
    tables = SearchTables(max_checkers=2)
    folded, side, out = (
        tables.checker(robot, grid, preset(n)) for n in ("folded", "side", "outstretched")
    )
    assert tables.checker(robot, grid, preset("outstretched")) is out
    assert tables.checker(robot, grid, preset("side")) is side
    assert tables.checker(robot, grid, preset("folded")) is not folded  # dropped, built again
    made = []
    first = tables.derived(side, ("s",), lambda: made.append(1) or "a")
    assert tables.derived(side, ("s",), lambda: made.append(1) or "b") == first == "a"
    tables.checker(robot, grid, preset("outstretched"))  # drops the side arm's, and what it derived
    assert tables.derived(side, ("s",), lambda: made.append(1) or "c") == "c"  # not kept
    assert made == [1, 1]
