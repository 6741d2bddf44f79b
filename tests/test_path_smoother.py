"""The SE(2) path's smoother: what it removes, what it keeps, and that its path stays clear."""

import dataclasses
import math

import numpy as np
import pytest

from npfield_wb.bench.planning_runs import planned_clearance
from npfield_wb.bench.sampling_planners import densify
from npfield_wb.errors import InputError
from npfield_wb.footprint import preset
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.arm_modes import ArmModes
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.planning.hybrid_astar import HybridAStar
from npfield_wb.planning.motion_primitives import FORWARD, REVERSE, ROTATE, arc_samples
from npfield_wb.planning.path_metrics import cusps, path_metrics, turns_in_place
from npfield_wb.planning.path_smoother import SmootherConfig, smooth_path
from npfield_wb.planning.se2_collision import FootprintCollisionChecker
from npfield_wb.planning.se2_path import SE2Path

SEARCH = GlobalPathConfig().hybrid_astar


def room(width_cells=80, height_cells=50) -> np.ndarray:
    occ = np.zeros((height_cells, width_cells), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    return occ


def driven(pieces: list[tuple[float, float, int]], start) -> SE2Path:
    """A path of `(length_m, turn_rad, direction)` pieces from `start (3,)`, sampled 2 cm /
    0.02 rad apart as the search samples its motions."""
    poses, dirs = [np.asarray(start, dtype=float)[None]], [np.zeros(1, np.int64)]
    for length, turn, direction in pieces:
        here = poses[-1][-1]
        local = arc_samples(direction * length, turn, 0.02, 0.02)
        c, s = math.cos(here[2]), math.sin(here[2])
        world = np.column_stack(
            [
                here[0] + c * local[:, 0] - s * local[:, 1],
                here[1] + s * local[:, 0] + c * local[:, 1],
                here[2] + local[:, 2],
            ]
        )
        poses.append(world)
        dirs.append(np.full(len(world), direction if length else ROTATE, np.int64))
    poses, dirs = np.vstack(poses), np.concatenate(dirs)
    return SE2Path("found", poses, dirs, modes=np.zeros(len(poses), np.int64))


def clear_all_along(checker, poses) -> float:
    return float(checker.clearance(densify(poses)).min())


def test_an_unneeded_turn_in_place_and_cusp_are_removed(robot):
    grid = OccupancyGrid(room(), 0.1, name="open room")
    checker = FootprintCollisionChecker(robot, grid, preset("folded"))
    # Forward 2 m, back 0.4 m, turn on the spot a quarter turn, forward 2 m: in an open room
    # neither the cusp nor the turn is needed.
    path = driven(
        [(2.0, 0.0, FORWARD), (0.4, 0.0, REVERSE), (0.0, math.pi / 2, 0), (2.0, 0.0, FORWARD)],
        [1.5, 1.0, 0.0],
    )
    assert cusps(path.poses) == 2 and turns_in_place(path.poses) == 1
    smoothed = smooth_path(path, [checker], search=SEARCH)
    assert cusps(smoothed.poses) == 0 and turns_in_place(smoothed.poses) == 0
    assert np.all(smoothed.direction[1:] == FORWARD)
    assert np.array_equal(smoothed.poses[0], path.poses[0])
    assert np.allclose(smoothed.poses[-1], path.poses[-1])
    before, after = path_metrics(path.poses), path_metrics(smoothed.poses)
    assert after["smoothness"] < before["smoothness"] / 10
    assert after["path_length_m"] < before["path_length_m"]
    # Samples as close as the check's motion bound needs, and clear all along.
    step = np.diff(smoothed.poses, axis=0)
    assert np.hypot(step[:, 0], step[:, 1]).max() <= checker.config.step_m + 1e-9
    assert np.abs(step[:, 2]).max() <= checker.config.step_rad + 1e-9
    assert clear_all_along(checker, smoothed.poses) >= checker.config.margin_m


def test_a_corner_is_cut_only_as_far_as_the_wall_allows(robot):
    # An L-shaped corridor 1.4 m wide: the path turns on the spot in the corner. A curve may
    # replace the turn, but no change may take the footprint closer than the margin.
    occ = np.ones((60, 60), dtype=bool)
    occ[4:18, 4:56] = False  # along x at y = 0.4-1.8 m
    occ[4:56, 42:56] = False  # up along y at x = 4.2-5.6 m
    grid = OccupancyGrid(occ, 0.1, name="L corridor")
    checker = FootprintCollisionChecker(robot, grid, preset("folded"))
    path = driven(
        [(3.7, 0.0, FORWARD), (0.0, math.pi / 2, 0), (3.5, 0.0, FORWARD)], [1.2, 1.1, 0.0]
    )
    assert clear_all_along(checker, path.poses) >= checker.config.margin_m
    smoothed = smooth_path(path, [checker], search=SEARCH)
    assert clear_all_along(checker, smoothed.poses) >= checker.config.margin_m
    assert turns_in_place(smoothed.poses) <= turns_in_place(path.poses)
    assert np.allclose(smoothed.poses[-1], path.poses[-1])


def test_a_planned_detour_stays_a_detour_and_clear(robot):
    # A wall from the floor up to y = 2.8 m between start and goal: the straight shortcut
    # through it is refused, and the smoothed path still goes over its top, clear by Coal.
    occ = room(80, 50)
    occ[:28, 36:44] = True
    grid = OccupancyGrid(occ, 0.1, name="wall")
    checker = FootprintCollisionChecker(robot, grid, preset("folded"))
    search = dataclasses.replace(SEARCH, max_expansions=20_000)
    path = HybridAStar(checker, search).plan(np.array([1.5, 1.5, 0.0]), np.array([6.5, 1.5, 0.0]))
    assert path.found
    smoothed = smooth_path(path, [checker], search=search)
    over = smoothed.poses[np.abs(smoothed.poses[:, 0] - 4.0) < 0.05]
    assert len(over) and over[:, 1].min() > 2.8 + 0.3
    assert clear_all_along(checker, smoothed.poses) >= checker.config.margin_m
    before, after = path_metrics(path.poses), path_metrics(smoothed.poses)
    assert after["smoothness"] <= before["smoothness"]


def test_reconfigurations_keep_their_base_poses_and_every_leg_its_arm(robot):
    occ = np.zeros((50, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 40:60] = True
    occ[20:30, 40:60] = False  # a corridor 1 m wide only the stowed arm passes
    corridor = OccupancyGrid(occ, 0.1, name="corridor")
    carried = preset("side")
    checker = FootprintCollisionChecker(robot, corridor, carried)
    modes = ArmModes(robot, corridor, carried, carried_checker=checker)
    search = dataclasses.replace(SEARCH, max_expansions=4000)
    planner = HybridAStar(checker, search, modes)
    path = planner.plan(np.array([1.5, 2.5, 0.0]), np.array([8.5, 2.5, 0.0]))
    assert path.found and len(path.reconfigurations) == 2
    smoothed = smooth_path(path, planner.checkers, search=search)
    for old, new in zip(path.reconfigurations, smoothed.reconfigurations, strict=True):
        assert np.allclose(smoothed.poses[new.index], old.pose)
        assert np.allclose(smoothed.poses[new.index + 1], old.pose)
        assert (new.from_mode, new.to_mode) == (old.from_mode, old.to_mode)
    assert len(smoothed.modes) == len(smoothed.poses)
    margin = checker.config.margin_m
    assert planned_clearance(robot, corridor, smoothed, carried).min() >= margin


def test_manoeuvre_counts_ignore_creep_and_see_real_ones():
    line = np.column_stack([np.linspace(0, 1, 51), np.zeros(51), np.zeros(51)])
    back = line[::-1].copy()
    assert cusps(np.vstack([line, back[1:]])) == 1
    # A 5 mm creep back is not a cusp.
    creep = np.array([[1.0, 0, 0], [0.995, 0, 0], [1.0, 0, 0], [1.2, 0, 0]])
    assert cusps(np.vstack([line, creep])) == 0
    spin = np.column_stack([np.ones(30), np.zeros(30), np.linspace(0, 1.0, 30)])
    assert turns_in_place(np.vstack([line, spin])) == 1
    wobble = np.column_stack([np.ones(30), np.zeros(30), 0.05 * np.sin(np.arange(30))])
    assert turns_in_place(np.vstack([line, wobble[:3]])) == 0


def test_bad_smoother_settings_are_refused():
    with pytest.raises(InputError, match="knot_m"):
        SmootherConfig(knot_m=0.0)
    with pytest.raises(InputError, match="w_smooth"):
        SmootherConfig(w_smooth=0.9)
