"""The safety filter: exact clearance of planned states, and a blind MPC kept off a wall."""

import numpy as np
import pytest

from npfield_wb import InputError
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.maps.generate import generate_map
from npfield_wb.mpc.controller import MPC, MPCConfig
from npfield_wb.mpc.dynamics import simulate
from npfield_wb.mpc.providers import ZeroPotential
from npfield_wb.mpc.reference import reference_states
from npfield_wb.mpc.safety_filter import SafetyFilter, SafetyFilterConfig, densify_states
from npfield_wb.potential.whole_body_distance import WholeBodyDistance


@pytest.fixture(scope="module")
def wall():
    """A 3 m x 8 m map, blocked from x = 3 m."""
    blocked = np.zeros((30, 80), dtype=bool)
    blocked[:, 30:] = True
    return OccupancyGrid(blocked, 0.1)


def test_clearance_is_the_exact_distance_with_each_states_arm(robot, wall):
    safety = SafetyFilter(robot, wall)
    folded, out = preset("folded"), preset("outstretched")
    states = np.array([[1.0, 1.5, 0.0, 0.0], [1.5, 1.5, 0.3, 0.2], [2.0, 1.4, 0.0, -0.3]])
    arm = np.stack([folded, out, folded])
    d = safety.clearance(states, arm)
    exact = WholeBodyDistance(robot, wall)
    for k in range(3):
        want = exact.distance(states[k, [0, 1, 3]][None], arm[k]).distance[0]
        assert d[k] == pytest.approx(want, abs=1e-9)
    # The outstretched arm reaches about 0.5 m further forward than the folded one.
    assert d[1] < exact.distance(states[1, [0, 1, 3]][None], folded).distance[0] - 0.3


def test_blocks_plans_that_come_close_not_those_that_leave(robot, wall):
    safety = SafetyFilter(robot, wall, SafetyFilterConfig(clearance_m=0.05))
    q = preset("folded")
    front = WholeBodyDistance(robot, wall).distance(np.array([[2.0, 1.5, 0.0]]), q).distance[0]
    # Where the folded robot's front is 0.03 m from the wall.
    x_touch = 2.0 + front - 0.03
    arm = np.stack([q] * 3)
    far = np.array([[1.0, 1.5, 0.5, 0.0], [1.05, 1.5, 0.5, 0.0], [1.1, 1.5, 0.5, 0.0]])
    assert not safety.blocks(far, arm)
    towards = far.copy()
    towards[:, 0] = [x_touch - 0.1, x_touch - 0.05, x_touch]
    assert safety.blocks(towards, arm)
    # Already closer than the clearance (0.03 m): backing away is allowed, going on is not.
    leaving = towards[::-1].copy()
    leaving[:, 0] = [x_touch, x_touch - 0.02, x_touch - 0.04]
    assert not safety.blocks(leaving, arm)
    onwards = leaving.copy()
    onwards[:, 0] = [x_touch, x_touch + 0.01, x_touch + 0.02]
    assert safety.blocks(onwards, arm)


def test_a_blind_mpc_with_the_filter_stops_short_of_the_wall(robot, wall):
    # No obstacle potential at all: only the filter knows the wall is there.
    q = preset("outstretched")
    exact = WholeBodyDistance(robot, wall)
    path = np.array([[1.0, 1.5], [7.5, 1.5]])
    closest = {}
    for name, safety in (("filtered", SafetyFilter(robot, wall)), ("blind", None)):
        mpc = MPC(ZeroPotential(), MPCConfig())
        state = np.array([0.6, 1.5, 0.0, 0.0])
        distances, braked = [], 0
        for _ in range(40):
            reference = reference_states(path, state[:2], 1.0, 0.1, 30)
            params = ZeroPotential().step_parameters(wall, None, [q] * 30)
            check = None
            if safety is not None:
                check = lambda s, f=safety: f.blocks(s, np.stack([q] * len(s)))  # noqa: E731
            plan = mpc.solve(state, reference, params, safety_check=check)
            braked += plan.braked
            state = simulate(mpc.config.vehicle(), state, plan.controls[:1], 0.1)[-1]
            distances.append(exact.distance(state[None, [0, 1, 3]], q).distance[0])
        closest[name] = (min(distances), braked, state[0])
    assert closest["blind"][0] < 0 and closest["blind"][1] == 0
    assert 0 < closest["filtered"][0] and closest["filtered"][1] > 0
    # It stopped at the wall, not somewhere far before it.
    assert closest["filtered"][0] < 0.3


def test_bad_input_is_named(robot, wall):
    with pytest.raises(InputError, match="clearance_m"):
        SafetyFilterConfig(clearance_m=-0.1)
    with pytest.raises(InputError, match="arm configurations"):
        SafetyFilter(robot, wall).clearance(np.zeros((3, 4)), np.zeros((2, 6)))


def test_the_grid_bound_never_exceeds_the_exact_clearance(robot):
    # Poses near the obstacles of a generated map, three arm poses: the filter skips Coal
    # wherever this bound already clears the plan.
    grid = generate_map(5).window((7.0, 7.0), 100, 0.1)
    safety = SafetyFilter(robot, grid)
    rng = np.random.default_rng(4)
    for name in ("folded", "outstretched", "side"):
        q = preset(name)
        states = np.column_stack(
            [rng.uniform(3, 7, 300), rng.uniform(3, 7, 300), np.zeros(300), rng.uniform(-3, 3, 300)]
        )
        arm = np.stack([q] * 300)
        exact = safety.clearance(states, arm)
        near = (exact > -0.05) & (exact < 0.5)
        assert near.sum() > 30
        assert np.all(safety.lower_bound(states, arm)[near] <= exact[near])


def test_the_motion_between_planned_states_is_checked():
    from npfield_wb.mpc.safety_filter import densify_states

    q1, q2 = np.zeros(6), np.full(6, 0.1)
    states = np.array([[0.0, 0.0, 0.0, 0.0], [0.1, 0.0, 0.5, 0.0], [0.1, 0.0, 0.0, 1.0]])
    dense, arm = densify_states(states, np.stack([q1, q1, q2]), 0.02, 0.02)
    assert np.allclose(dense[0], states[0])
    steps = np.diff(dense[:6], axis=0)
    assert np.all(np.hypot(steps[:, 0], steps[:, 1]) <= 0.02 + 1e-12)
    # The rotation in place between the arm change is there with both arms.
    turning = dense[6:]
    assert len(turning) == 2 * 50 and np.isclose(turning[:, 3].max(), 1.0)
    assert {tuple(a) for a in arm[6:]} == {tuple(q1), tuple(q2)}


def test_the_robot_can_always_brake_clear_from_where_the_filter_lets_it_go(robot):
    # A blind MPC (no potential) told to turn left just in front of a wall, at full speed:
    # a plan that turns away from the wall is clear, but braking straight on from where its
    # first control leaves the robot must be clear too, or a refused next plan would carry
    # the robot into the wall.
    blocked = np.zeros((80, 40), dtype=bool)
    blocked[:, 30:] = True
    grid = OccupancyGrid(blocked, 0.1)
    q = preset("outstretched")
    safety = SafetyFilter(robot, grid)
    exact = WholeBodyDistance(robot, grid)
    mpc = MPC(ZeroPotential(), MPCConfig())
    path = np.array([[0.6, 1.5], [2.2, 1.5], [2.2, 7.5]])
    state = np.array([0.6, 1.5, 0.0, 0.0])
    worst = np.inf
    for _ in range(60):
        reference = reference_states(path, state[:2], 1.0, 0.1, 30)
        params = ZeroPotential().step_parameters(grid, None, [q] * 30)
        check = lambda s: safety.blocks(s, np.stack([q] * len(s)))  # noqa: E731
        plan = mpc.solve(state, reference, params, safety_check=check)
        state = simulate(mpc.config.vehicle(), state, plan.controls[:1], 0.1)[-1]
        stop = simulate(mpc.config.vehicle(), state, mpc._braking(state), 0.1)
        dense, _ = densify_states(stop, np.stack([q] * len(stop)), 0.02, 0.02)
        worst = min(worst, exact.distance(dense[:, [0, 1, 3]], q).distance.min())
    # Checking the plan's own states only, braking straight on came to 0.033 m here.
    assert worst >= safety.config.clearance_m - safety.config.tolerance_m
    assert state[1] > 2.5  # it went round the corner, not stopped before it
