"""Map changes during a run: events, partial pose-table rebuilds, replanning around them."""

import numpy as np
import pytest

from npfield_wb import InputError
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.maps.generate import generate_map
from npfield_wb.mpc.grid_provider import GridPotentialProvider, GridProviderConfig
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.potential.pose_table import pose_table, refreshed_pose_table
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.map_events import MapEvent, applied, read_map_events


def _free_box(grid):
    """A 0.6 m x 0.3 m box around the inner free cell farthest from any obstacle."""
    from npfield_wb.maps.sdf import signed_distance_field

    sdf = signed_distance_field(grid)
    inner = np.full(sdf.shape, -np.inf)
    inner[15:-15, 15:-15] = sdf[15:-15, 15:-15]  # 1.5 m from the map's edge
    row, col = np.unravel_index(np.argmax(inner), grid.shape)
    x, y = grid.cell_centers(row, col)
    return (x - 0.3, y - 0.15, x + 0.3, y + 0.15)


def test_events_change_the_cells_their_boxes_overlap(tmp_path):
    grid = OccupancyGrid(np.zeros((20, 30), dtype=bool), 0.1)
    door = MapEvent(1.0, (1.02, 0.55, 1.18, 0.61))  # inside cells: columns 10-11, row 5-6
    after = applied(grid, [door])
    assert after.blocked.sum() == 4 and after.blocked[5:7, 10:12].all()
    assert not grid.blocked.any()  # the map given is left as it was
    opened = applied(after, [MapEvent(2.0, (1.15, 0.65, 1.15, 0.65), appear=False)])
    assert opened.blocked.sum() == 3 and not opened.blocked[6, 11]
    path = tmp_path / "events.csv"
    path.write_text("t,appear,x0,y0,x1,y1\n2.0,0,1.1,0.6,1.1,0.6\n1.0,1,1.02,0.55,1.18,0.61\n")
    assert [e.time_s for e in read_map_events(path)] == [1.0, 2.0]
    path.write_text("t,appear,x0,y0,x1,y1\n1.0,2,0,0,1,1\n")
    with pytest.raises(InputError, match="appear must be 0 or 1"):
        read_map_events(path)
    with pytest.raises(InputError, match="x0 <= x1"):
        MapEvent(0.0, (1.0, 0.0, 0.5, 1.0))


@pytest.mark.parametrize("appear", [True, False])
def test_a_refreshed_pose_table_equals_a_full_rebuild(robot, appear):
    grid = generate_map(4).window((7.0, 7.0), 90, 0.1)
    box = _free_box(grid)
    if not appear:
        grid = applied(grid, [MapEvent(0.0, box)])
    after = applied(grid, [MapEvent(1.0, box, appear)])
    footprint = robot.footprint(preset("outstretched"))
    before_table = pose_table(grid, footprint, 16, pad=3)
    refreshed = refreshed_pose_table(before_table, grid, after, footprint, pad=3)
    full = pose_table(after, footprint, 16, pad=3)
    np.testing.assert_array_equal(refreshed.distance, full.distance)
    np.testing.assert_array_equal(refreshed.potential, full.potential)
    assert not np.array_equal(before_table.distance, full.distance)
    # A table built without its potential (the SE(2) check's) is refreshed without it.
    bare = refreshed_pose_table(
        pose_table(grid, footprint, 16, pad=3, with_potential=False), grid, after, footprint, pad=3
    )
    np.testing.assert_array_equal(bare.distance, full.distance)
    assert bare.potential is None


def test_a_refreshed_pose_table_with_free_space_beyond_the_edge_equals_a_full_rebuild(robot):
    # Beyond an open edge the distance continues into free space, so a box that appears near
    # the edge changes table cells whose footprint reaches past it.
    grid = OccupancyGrid(np.zeros((40, 50), dtype=bool), 0.1)
    after = applied(grid, [MapEvent(1.0, (2.0, 0.05, 2.2, 0.25))])
    footprint = robot.footprint(preset("outstretched"))
    before_table = pose_table(grid, footprint, 16, pad=3, outside_is_obstacle=False)
    refreshed = refreshed_pose_table(
        before_table, grid, after, footprint, pad=3, outside_is_obstacle=False
    )
    full = pose_table(after, footprint, 16, pad=3, outside_is_obstacle=False)
    np.testing.assert_array_equal(refreshed.distance, full.distance)
    np.testing.assert_array_equal(refreshed.potential, full.potential)
    # Its distance equals the distance on the map with the free space drawn around it.
    drawn = pose_table(after.framed(20), footprint, 16, pad=0)
    np.testing.assert_array_equal(full.distance, drawn.distance[:, 17:-17, 17:-17])


def test_the_grid_provider_takes_a_map_update(robot):
    grid = generate_map(4).window((7.0, 7.0), 90, 0.1)
    q = preset("folded")
    provider = GridPotentialProvider(robot, grid, [q], GridProviderConfig(headings=16))
    box = _free_box(grid)
    after = applied(grid, [MapEvent(1.0, box)])
    old = provider.function()
    assert provider.update_map(after) and provider.function() is not old
    fresh = GridPotentialProvider(robot, after, [q], GridProviderConfig(headings=16))
    pose = np.array([0.5 * (box[0] + box[2]), box[1] - 0.45, 0.0])
    assert float(provider.function()(pose, 0.0)[0]) == pytest.approx(
        float(fresh.function()(pose, 0.0)[0]), abs=1e-9
    )
    assert float(old(pose, 0.0)[0]) < float(fresh.function()(pose, 0.0)[0]) - 1.0
    provider.step_parameters(after, pose, q[None])  # the new map is the provider's now
    with pytest.raises(InputError, match="shape"):
        provider.update_map(OccupancyGrid(np.zeros((10, 10), dtype=bool), 0.1))


def test_a_passage_that_closes_mid_run_is_planned_around(robot):
    # Two ways past a central block; the lower one is shorter and planned first. At 2 s,
    # with the robot still 2.5 m before it, a box closes the lower way: the path is blocked,
    # planned again through the upper way, and the goal is reached without a touch.
    blocked = np.zeros((70, 100), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[20:55, 40:60] = True
    grid = OccupancyGrid(blocked, 0.1)
    q = preset("folded")
    provider = GridPotentialProvider(robot, grid, [q], GridProviderConfig(headings=24))
    door = MapEvent(2.0, (4.8, 0.0, 5.2, 2.0))
    run = run_closed_loop(
        grid,
        robot,
        provider,
        (1.0, 3.0, 0.0),
        (9.0, 3.0, 0.0),
        ArmSchedule.constant(q),
        loop=LoopConfig(time_limit_s=60.0),
        map_events=[door],
    )
    assert run.map_updates == [{"time_s": 2.0, "events": 1, "blocked": True, "replanned": True}]
    assert run.success and run.contact_m.min() > 0
    assert run.states[:, 1].max() > 5.5  # it went the upper way
    before = run.states[run.times <= 2.0]
    assert before[:, 1].min() < 2.9  # it had been heading for the lower way
    # Judged on the map as it ended: the box is there, and nothing touched it.
    closed = applied(grid, [door])
    from npfield_wb.mpc.dynamics import DiffDrive
    from npfield_wb.sim.clearance import motion_clearance

    along = motion_clearance(robot, closed, run.states, run.controls, run.arm, DiffDrive(), 0.1)
    assert along.min() > 0


def test_a_run_is_the_same_on_a_loaded_machine(robot):
    """Steps are bounded by iterations, not wall-clock time (`MPCConfig.budget_s` is None),
    and so is the global search once its time budget is off (`GlobalPathConfig.budget_s`
    None, as the benchmarks run it; `plan`'s default is 10 s, as Nav2's): a closed-loop run
    with a CPU hog on every core beside it is identical, state for state, to the same run on
    an idle machine. (The whole suite was also run once with such a hog beside it and passed
    the same: docs/benchmarks.md, "Reliability".)"""
    import os
    import subprocess
    import sys

    blocked = np.zeros((40, 60), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[10:30, 28:32] = True
    grid = OccupancyGrid(blocked, 0.1)
    q = preset("folded")

    def drive():
        provider = GridPotentialProvider(robot, grid, [q], GridProviderConfig(headings=16))
        return run_closed_loop(
            grid,
            robot,
            provider,
            (1.0, 2.0, 0.0),
            (5.0, 2.0, 0.0),
            ArmSchedule.constant(q),
            loop=LoopConfig(time_limit_s=12.0, global_path=GlobalPathConfig(budget_s=None)),
        )

    idle = drive()
    hogs = [
        subprocess.Popen([sys.executable, "-c", "while True: pass"])
        for _ in range(os.cpu_count() or 2)
    ]
    try:
        loaded = drive()
    finally:
        for hog in hogs:
            hog.kill()
    assert len(idle.states) > 30
    np.testing.assert_array_equal(idle.states, loaded.states)
    np.testing.assert_array_equal(idle.controls, loaded.controls)
    assert idle.solver_failures == loaded.solver_failures
