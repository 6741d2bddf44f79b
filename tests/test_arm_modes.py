"""Stowing the arm to pass: arm motions and their continuous check, the SE(2) search with arm
modes, and its execution in the closed loop."""

import dataclasses
import math

import numpy as np
import pinocchio as pin
import pytest

from npfield_wb.bench.planning_runs import planned_clearance
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.errors import InputError
from npfield_wb.footprint import preset
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.provider_factory import make_provider
from npfield_wb.planning.arm_modes import CARRIED, STOWED, ArmModes, StowConfig, same_arm_pose
from npfield_wb.planning.arm_motion import ArmMotionConfig, ArmMotionPlanner, timed
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.planning.hybrid_astar import HybridAStar
from npfield_wb.planning.se2_collision import FootprintCollisionChecker
from npfield_wb.potential.whole_body_distance import WholeBodyDistance
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop

SEARCH = GlobalPathConfig().hybrid_astar  # what `plan` searches with


def corridor_map() -> OccupancyGrid:
    """10 x 5 m, a 2 m thick wall at x = 4-6 m with a corridor 1.0 m wide at y = 2-3 m: wider
    than the Husky (0.67 m) and narrower than the arm held to the side at any heading."""
    occ = np.zeros((50, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 40:60] = True
    occ[20:30, 40:60] = False
    return OccupancyGrid(occ, 0.1, name="corridor")


@pytest.fixture(scope="module")
def corridor():
    return corridor_map()


START, GOAL = np.array([1.5, 2.5, 0.0]), np.array([8.5, 2.5, 0.0])


def test_the_side_arm_is_stowed_before_the_corridor_and_taken_back_after(robot, corridor):
    carried = preset("side")
    checker = FootprintCollisionChecker(robot, corridor, carried)
    # Bounded by expansions, not seconds, so that neither depends on the machine's load.
    search = dataclasses.replace(SEARCH, max_expansions=4000)
    assert not HybridAStar(checker, search).plan(START, GOAL).found
    modes = ArmModes(robot, corridor, carried, carried_checker=checker)
    path = HybridAStar(checker, search, modes).plan(START, GOAL)
    assert path.found
    stow, unstow = path.reconfigurations
    assert (stow.from_mode, stow.to_mode) == (CARRIED, STOWED)
    assert (unstow.from_mode, unstow.to_mode) == (STOWED, CARRIED)
    # Stowed in front of the wall (the side arm reaches about 0.9 m), back out after it, and
    # not long before or after: the carried pose is given up only where it has to be.
    assert 2.5 < stow.pose[0] < 4.0
    assert 6.0 < unstow.pose[0] < 7.5
    assert same_arm_pose(stow.motion.end, preset("folded"))
    assert np.array_equal(unstow.motion.end, carried)
    assert path.modes[-1] == CARRIED
    in_wall = (path.poses[:, 0] > 3.9) & (path.poses[:, 0] < 6.1)
    assert np.all(path.modes[in_wall] == STOWED)
    # The base stands still during each motion: the pose after it is the same.
    for rc in path.reconfigurations:
        assert np.allclose(path.poses[rc.index], path.poses[rc.index + 1])
    # Every leg with its own arm, and every arm motion, keeps the margin by Coal.
    assert planned_clearance(robot, corridor, path, carried).min() >= checker.config.margin_m


def test_where_the_carried_pose_fits_the_plan_does_not_stow(robot):
    occ = np.zeros((50, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    grid = OccupancyGrid(occ, 0.1, name="open room")
    carried = preset("side")
    checker = FootprintCollisionChecker(robot, grid, carried)
    plain = HybridAStar(checker, SEARCH).plan(START, GOAL, budget_s=10.0)
    modes = ArmModes(robot, grid, carried, carried_checker=checker)
    path = HybridAStar(checker, SEARCH, modes).plan(START, GOAL, budget_s=10.0)
    assert plain.found and path.found
    assert path.reconfigurations == ()
    assert np.all(path.modes == CARRIED)
    assert np.allclose(path.poses, plain.poses)


def detour_map() -> OccupancyGrid:
    """10 x 20 m, a 2 m thick wall at x = 4-6 m with a corridor 1.3 m wide at y = 2-3.3 m,
    which the folded arm passes and the arm held to the side does not, and a 2.9 m gap at
    y = 17-19.9 m, which both pass: a long way round for the carried side arm."""
    occ = np.zeros((200, 100), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 40:60] = True
    occ[20:33, 40:60] = False
    occ[170:199, 40:60] = False
    return OccupancyGrid(occ, 0.1, name="detour")


def test_where_the_carried_pose_has_a_way_within_the_budget_the_plan_does_not_stow(robot):
    # The carried pose alone gets 10 expansions first, too few for the way round (about 200);
    # the search with switches then finds the shorter way, stowed through the corridor. The
    # carried search goes on with what is left of the budget and finds the way round.
    grid, carried = detour_map(), preset("side")
    start, goal = np.array([1.5, 2.65, 0.0]), np.array([8.5, 2.65, 0.0])
    checker = FootprintCollisionChecker(robot, grid, carried)
    plain = HybridAStar(checker, SEARCH).plan(start, goal)
    assert plain.found and plain.poses[:, 1].max() > 17.0
    plans = {}
    for budget in (150, 2000):
        search = dataclasses.replace(SEARCH, max_expansions=budget)
        modes = ArmModes(robot, grid, carried, StowConfig(carried_first_expansions=10), checker)
        plans[budget] = HybridAStar(checker, search, modes).plan(start, goal)
    # Within 150 expansions in all, what the stowing search leaves is too few for the way round.
    short = plans[150]
    assert short.found and len(short.reconfigurations) == 2
    assert short.expansions == 150  # the carried search went on with the rest, and it counts
    assert short.poses[:, 1].max() < 4.0
    path = plans[2000]
    assert path.found and path.reconfigurations == () and np.all(path.modes == CARRIED)
    # The search goes on from where it stopped: the same expansions as one uninterrupted.
    assert path.poses.shape == plain.poses.shape and np.allclose(path.poses, plain.poses)
    assert path.cost == pytest.approx(plain.cost)
    assert plain.expansions < path.expansions <= 2000


def test_a_search_with_switches_out_of_budget_stows_throughout(robot, corridor):
    # 90 expansions: 45 for the carried pose alone (no way through), then 30 for the search
    # with switches (too few here) and 15 kept for the arm stowed throughout (enough).
    search = dataclasses.replace(SEARCH, max_expansions=90)
    carried = preset("side")
    checker = FootprintCollisionChecker(robot, corridor, carried)
    plans = {}
    for kept in (0, 3000):
        modes = ArmModes(robot, corridor, carried, StowConfig(throughout_expansions=kept), checker)
        plans[kept] = HybridAStar(checker, search, modes).plan(START, GOAL)
    assert plans[0].outcome == "budget"
    path = plans[3000]
    assert path.found and path.expansions <= 90
    stow, unstow = path.reconfigurations
    assert stow.index == 0 and np.array_equal(stow.pose, START)
    assert (stow.from_mode, stow.to_mode, unstow.from_mode, unstow.to_mode) == (
        CARRIED,
        STOWED,
        STOWED,
        CARRIED,
    )
    assert unstow.index == len(path.poses) - 2 and np.allclose(unstow.pose[:2], GOAL[:2], atol=0.1)
    assert path.modes[0] == path.modes[-1] == CARRIED and np.all(path.modes[1:-1] == STOWED)
    folded = FootprintCollisionChecker(robot, corridor, preset("folded"))
    assert folded.valid(path.poses[1:-1]).all()
    assert not checker.valid(path.poses[1:-1]).all()  # the carried arm would not pass
    assert same_arm_pose(stow.motion.end, preset("folded"))
    assert np.array_equal(unstow.motion.end, carried)
    assert [leg.stop - leg.start for leg in path.legs()] == [1, len(path.poses) - 2, 1]


def test_a_search_that_starts_stowed_ends_carried(robot, corridor):
    carried = preset("side")
    checker = FootprintCollisionChecker(robot, corridor, carried)
    modes = ArmModes(robot, corridor, carried, carried_checker=checker)
    inside = np.array([5.0, 2.5, 0.0])  # in the corridor, where only the stowed arm fits
    path = HybridAStar(checker, SEARCH, modes).plan(
        inside, GOAL, budget_s=10.0, start_arm=preset("folded")
    )
    assert path.found
    (unstow,) = path.reconfigurations
    assert unstow.from_mode == STOWED and unstow.pose[0] > 6.0
    with pytest.raises(InputError, match="neither the carried nor the stowed"):
        HybridAStar(checker, SEARCH, modes).plan(inside, GOAL, start_arm=preset("outstretched"))


def sweep_pillar_map() -> tuple[OccupancyGrid, np.ndarray]:
    """A pillar (one 10 cm cell) beside the robot that the arm's straight fold from the side
    sweeps through, more than 0.15 m from where the arm is at either end."""
    occ = np.zeros((60, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[36, 30] = True  # the cell [3.0, 3.1] x [3.6, 3.7] m
    return OccupancyGrid(occ, 0.1, name="pillar"), np.array([3.0, 3.0, 0.0])


def test_an_arm_motion_that_would_sweep_through_an_obstacle_is_not_planned(robot):
    grid, pose = sweep_pillar_map()
    exact = WholeBodyDistance(robot, grid)
    side, folded = preset("side"), preset("folded")
    planner = ArmMotionPlanner(robot, grid, ArmMotionConfig(planner_budget_s=2.0))
    straight_end = planner.nearest_equivalent(side, folded)
    line = timed(np.stack([side, straight_end]), 1.0).samples(0.01)
    # The pillar is clear at both ends and hit on the way.
    assert exact.moving(pose, line[[0, -1]]).min() > 0.1
    assert exact.moving(pose, line).min() < 0.0
    assert not planner.segment_clear(pose, side, straight_end)
    # Another motion is chosen: the pan joint turning the other way round, or OMPL's path.
    motion = planner.plan(pose, side, folded)
    assert motion is not None
    assert same_arm_pose(motion.end, folded)
    assert not (len(motion.configurations) == 2 and np.allclose(motion.end, straight_end))
    assert exact.moving(pose, motion.samples(0.01)).min() >= planner.config.margin_m - 1e-3


def test_where_no_straight_motion_is_clear_the_joint_space_planner_finds_one(robot):
    # A second pillar in front of the robot blocks the other way round (the pan joint turning
    # the long way sweeps the arm across the front): only a motion that first draws the arm
    # in passes between them.
    grid, pose = sweep_pillar_map()
    occ = grid.blocked.copy()
    occ[30, 38] = True  # the cell [3.8, 3.9] x [3.0, 3.1] m
    grid = OccupancyGrid(occ, 0.1, name="two pillars")
    exact = WholeBodyDistance(robot, grid)
    side, folded = preset("side"), preset("folded")
    planner = ArmMotionPlanner(robot, grid, ArmMotionConfig(planner_budget_s=3.0))
    assert planner.straight(pose, side, folded) is None
    motion = planner.plan(pose, side, folded)
    assert motion is not None and len(motion.configurations) > 2
    assert same_arm_pose(motion.end, folded)
    assert exact.moving(pose, motion.samples(0.01)).min() >= planner.config.margin_m - 1e-3
    # Timed by the slowest joint of each segment.
    steps = np.abs(np.diff(motion.configurations, axis=0)).max(axis=1)
    assert np.allclose(np.diff(motion.times), steps / planner.config.joint_speed_rad_s)


def test_the_continuous_check_never_passes_a_segment_that_touches(robot):
    # Random segments between valid configurations beside a wall: whatever the check passes
    # is clear at 0.005 rad samples; and some it refuses do touch (the test can tell).
    occ = np.zeros((40, 40), dtype=bool)
    occ[:, 27:] = True  # a wall 0.7 m to the right of the pose's x
    grid = OccupancyGrid(occ, 0.1, name="wall")
    pose = np.array([2.0, 2.0, 0.0])
    planner = ArmMotionPlanner(robot, grid)
    exact = WholeBodyDistance(robot, grid)
    data = robot.collision_model.createData()
    rng = np.random.default_rng(3)
    passed = refused_touching = 0
    while passed < 6 or refused_touching < 2:
        a, b = rng.uniform(robot.lower / 3, robot.upper / 3, size=(2, 6))
        if not (robot.is_valid(a) and robot.is_valid(b)):
            continue
        samples = timed(np.stack([a, b]), 1.0).samples(0.005)
        if planner.segment_clear(pose, a, b):
            passed += 1
            assert exact.moving(pose, samples).min() >= planner.config.margin_m - 1e-9
            for q in samples[::5]:
                pin.computeDistances(robot.model, robot.data, robot.collision_model, data, q)
                assert min(r.min_distance for r in data.distanceResults) > 0
                assert robot.ground_clearance(q) >= robot.ground_margin
        elif exact.moving(pose, samples).min() < planner.config.margin_m:
            refused_touching += 1


def test_arm_motions_are_timed_by_the_slowest_joint():
    motion = timed(
        np.array([[0.0] * 6, [1.0, -2.0, 0.5, 0, 0, 0], [1.0, -2.0, 0.5, 0, 0, 0.5]]), 0.5
    )
    assert np.allclose(motion.times, [0.0, 4.0, 5.0])
    assert np.allclose(motion.at(2.0), [0.5, -1.0, 0.25, 0, 0, 0])
    assert np.allclose(motion.at(9.0), motion.end)


def test_stow_settings_are_checked():
    with pytest.raises(InputError, match="six finite angles"):
        StowConfig(stow=(0.0, 1.0))
    with pytest.raises(InputError, match="stowed_factor"):
        StowConfig(stowed_factor=0.5)
    with pytest.raises(InputError, match="joint_speed_rad_s"):
        ArmMotionConfig(joint_speed_rad_s=0.0)
    with pytest.raises(InputError, match="needs the SE\\(2\\) planner"):
        GlobalPathConfig(planner="theta_star", stow=StowConfig())


def test_the_closed_loop_stows_to_pass_and_the_trajectory_follows_the_arm_motion(robot, corridor):
    carried = preset("side")
    provider = make_provider("grid", robot, corridor, np.stack([carried, preset("folded")]))
    # An expansion budget, as below, not the 10 s default.
    loop = LoopConfig(global_path=GlobalPathConfig(stow=StowConfig()).with_budget(3000))
    run = run_closed_loop(
        corridor, robot, provider, START, GOAL, ArmSchedule.constant(carried), loop=loop
    )
    assert run.outcome == "reached"
    assert np.array_equal(run.arm[-1], carried)
    assert len(run.reconfigurations) == 2
    assert run.clearance_m.min() > 0
    for r in run.reconfigurations:
        assert r["min_clearance_m"] >= 0.05
        during = (run.times >= r["time_s"]) & (run.times < r["time_s"] + r["duration_s"] - 1e-9)
        # The base holds still while the arm moves, and the arm follows the timed motion.
        assert np.ptp(run.states[during, 0]) < 0.01 and np.ptp(run.states[during, 1]) < 0.01
        start = np.asarray(r["from"])
        end = np.asarray(r["to"])
        frac = (run.times[during] - r["time_s"]) / r["duration_s"]
        assert np.allclose(run.arm[during], start + frac[:, None] * (end - start), atol=1e-9)
        assert len(np.unique(run.arm[during], axis=0)) == during.sum()
    # Stowed only in between: the folded footprint passes the corridor.
    wall = (run.states[:, 0] > 3.9) & (run.states[:, 0] < 6.1)
    assert all(same_arm_pose(q, preset("folded")) for q in run.arm[wall])
    assert math.isclose(run.metrics()["reconfiguration_s"], 5.6, abs_tol=0.5)


def test_a_joint_space_search_bounded_by_checks_repeats_exactly(robot):
    # The two-pillar case, bounded by validity checks instead of seconds, as the benchmarks
    # are: the same motion each time, whatever the machine's load.
    grid, pose = sweep_pillar_map()
    occ = grid.blocked.copy()
    occ[30, 38] = True
    grid = OccupancyGrid(occ, 0.1, name="two pillars")
    config = ArmMotionConfig(planner_budget_s=None, planner_checks=2000)
    motions = [
        ArmMotionPlanner(robot, grid, config).searched(pose, preset("side"), preset("folded"))
        for _ in range(2)
    ]
    assert motions[0] is not None and len(motions[0].configurations) > 2
    np.testing.assert_array_equal(motions[0].configurations, motions[1].configurations)
    with pytest.raises(InputError, match="planner_budget_s or planner_checks"):
        ArmMotionConfig(planner_budget_s=None)


def test_a_path_planned_again_while_the_arm_is_stowed_unstows_after(monkeypatch, robot, corridor):
    # Replanning every second: some plans start with the arm stowed, in the corridor.
    from npfield_wb.control import global_planning

    planned, plan = [], global_planning.plan_global_path

    def recording(*args, **kwargs):
        try:
            path = plan(*args, **kwargs)
        except InputError as error:
            planned.append((kwargs.get("start_arm"), error))
            raise
        planned.append((kwargs.get("start_arm"), path))
        return path

    monkeypatch.setattr(global_planning, "plan_global_path", recording)
    carried, folded = preset("side"), preset("folded")
    provider = make_provider("grid", robot, corridor, np.stack([carried, folded]))
    # An expansion budget (3,000), not the 10 s default: each plan made carried searches its
    # whole budget before it stows, and so does not depend on the machine's load.
    stow = GlobalPathConfig(stow=StowConfig()).with_budget(3000)
    loop = LoopConfig(global_path=stow, replan_period_s=1.0)
    run = run_closed_loop(
        corridor, robot, provider, START, GOAL, ArmSchedule.constant(carried), loop=loop
    )
    stowed = [path for arm, path in planned if arm is not None and same_arm_pose(arm, folded)]
    assert len(stowed) >= 3
    assert not any(isinstance(path, InputError) for _, path in planned)
    # Each plan made stowed takes the carried pose back at its end.
    assert all(path.se2.modes[-1] == CARRIED for path in stowed)
    assert run.outcome == "reached" and np.array_equal(run.arm[-1], carried)
    assert run.clearance_m.min() > 0
