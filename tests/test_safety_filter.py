"""The safety filter: exact clearance of planned states, and a blind MPC kept off a wall."""

import numpy as np
import pytest

from npfield_wb import InputError
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.maps.generate import generate_map
from npfield_wb.mpc.dynamics import DiffDrive, motion_between, simulate
from npfield_wb.mpc.grid_provider import GridPotentialProvider
from npfield_wb.mpc.providers import ZeroPotential
from npfield_wb.mpc.reference import reference_states
from npfield_wb.mpc.safety_filter import SafetyFilter, SafetyFilterConfig
from npfield_wb.mpc.solver import MPC, MPCConfig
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
                check = lambda s, k, f=safety: f.blocks(s, np.stack([q] * len(s)))  # noqa: E731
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


def test_the_motion_between_control_steps_is_sampled_densely():
    vehicle = DiffDrive()
    controls = np.array([[3.0, 2.0], [0.0, -2.0], [-3.0, 0.5]])
    states = simulate(vehicle, np.array([0.0, 0.0, 0.7, 0.3]), controls, 0.1)
    sampled, step = motion_between(vehicle, states, controls, 0.1, 0.02, 0.02)
    # Each step's samples start at its state and end at the next, exactly as simulated.
    for k in range(3):
        rows = sampled[step == k]
        assert np.array_equal(rows[0], states[k]) and np.array_equal(rows[-1], states[k + 1])
        gaps = np.diff(rows, axis=0)
        assert np.all(np.hypot(gaps[:, 0], gaps[:, 1]) <= 0.02 + 1e-12)
        assert np.all(np.abs(gaps[:, 3]) <= 0.02 + 1e-12)
    # Finer sub-steps of the same ODE agree with the samples to well below a millimetre.
    fine = simulate(vehicle, states[1], np.repeat(controls[1:2], 100, axis=0), 0.001)
    rows = sampled[step == 1]
    at = np.round(np.linspace(0, 100, len(rows))).astype(int)
    assert np.abs(fine[at, :2] - rows[:, :2]).max() < 1e-4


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
        check = lambda s, k: safety.blocks(s, np.stack([q] * len(s)))  # noqa: E731
        plan = mpc.solve(state, reference, params, safety_check=check)
        state = simulate(mpc.config.vehicle(), state, plan.controls[:1], 0.1)[-1]
        braking = mpc._braking(state)
        stop = simulate(mpc.config.vehicle(), state, braking, 0.1)
        dense, _ = motion_between(mpc.config.vehicle(), stop, braking, 0.1, 0.02, 0.02)
        worst = min(worst, exact.distance(dense[:, [0, 1, 3]], q).distance.min())
    # Checking the plan's own states only, braking straight on came to 0.033 m here.
    assert worst >= safety.config.clearance_m - safety.config.tolerance_m
    assert state[1] > 2.5  # it went round the corner, not stopped before it


def _one_block():
    """A 6 m x 6 m map with one blocked cell, [3.0, 3.1] x [3.0, 3.1]."""
    blocked = np.zeros((60, 60), dtype=bool)
    blocked[30, 30] = True
    return OccupancyGrid(blocked, 0.1)


def test_the_grid_bound_holds_where_a_search_makes_it_tightest(robot):
    # An adversarial search, not random poses alone: from the 8 random poses (of 20,000
    # around a one-cell block) where the grid bound comes closest to the exact distance,
    # Nelder-Mead pushes the pose (sub-cell offsets, cell corners, grazing headings) to make
    # the excess of the grid distance over the exact one as large as it can. The bound
    # must hold at every pose the search visits.
    from scipy.optimize import minimize

    from npfield_wb.potential.grid_distance import GRID_BOUND_CELLS

    grid = _one_block()
    safety = SafetyFilter(robot, grid)
    rng = np.random.default_rng(3)
    worst = 0.0
    for name in ("folded", "outstretched"):
        q = preset(name)
        visited = []

        def excess(pose, q=q, visited=visited):
            state = np.array([[pose[0], pose[1], 0.0, pose[2]]])
            bound = safety.lower_bound(state, q[None])[0]
            if bound <= 0:
                return 0.0
            exact = safety.clearance(state, q[None])[0]
            visited.append((bound, exact))
            return (bound - exact) / 0.1 + GRID_BOUND_CELLS

        poses = np.column_stack(
            [rng.uniform(1.5, 4.5, 20000), rng.uniform(1.5, 4.5, 20000), rng.uniform(-3, 3, 20000)]
        )
        states = np.column_stack([poses[:, :2], np.zeros(len(poses)), poses[:, 2]])
        bound = safety.lower_bound(states, np.stack([q] * len(states)))
        near = np.flatnonzero((bound > 0) & (bound < 0.2))
        exact = safety.clearance(states[near], np.stack([q] * len(near)))
        for i in near[np.argsort(exact - bound[near])[:8]]:
            simplex = poses[i] + np.vstack([np.zeros(3), 0.01 * np.eye(3)])
            options = {"initial_simplex": simplex, "xatol": 1e-5, "fatol": 1e-7, "maxiter": 300}
            minimize(lambda p: -excess(p), poses[i], method="Nelder-Mead", options=options)
        visited = np.array(visited)
        assert len(visited) > 500
        assert np.all(visited[:, 0] <= visited[:, 1])
        worst = max(worst, float(((visited[:, 0] - visited[:, 1]) / 0.1).max()) + GRID_BOUND_CELLS)
    # The search got within a third of a cell of the proven worst case (random poses alone
    # stop near 0.7 cells).
    assert 0.8 < worst < GRID_BOUND_CELLS


def test_the_filter_decides_at_the_threshold_by_the_exact_distance(robot):
    # Poses whose exact clearance lies 1 mm above and 1 mm below the threshold, at a blocked
    # cell's corner (approached diagonally, where the grid bound is tightest) and grazing its
    # side, with the outstretched arm's tip: the filter lets the one pass and stops the other.
    grid = _one_block()
    safety = SafetyFilter(robot, grid)
    exact = WholeBodyDistance(robot, grid)
    c = safety.config.clearance_m
    for name, direction in (("folded", (1.0, 1.0)), ("outstretched", (1.0, 0.0))):
        q = preset(name)
        far = np.array([1.0, 1.0, 0.0, 0.0]) if name == "folded" else np.array([0.5, 3.05, 0, 0])
        step = np.asarray(direction) / np.linalg.norm(direction)

        def at(s, far=far, step=step, q=q):
            pose = np.r_[far[:2] + s * step, 0.0]
            return exact.distance(pose[None], q).distance[0]

        # The distance along the approach falls monotonically: bisect for d = c +- 1 mm.
        for target, blocked in ((c + 0.001, False), (c - 0.001, True)):
            lo, hi = 0.0, 4.0
            for _ in range(50):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if at(mid) > target else (lo, mid)
            s = np.linspace(0.0, lo, int(lo / 0.02) + 2)
            states = np.column_stack([far[:2] + s[:, None] * step, np.zeros((len(s), 2))])
            assert abs(at(lo) - target) < 1e-4
            assert safety.blocks(states, np.stack([q] * len(s))) is blocked


def test_a_touch_between_two_control_steps_is_caught(robot):
    # The outstretched arm swings at 2 rad/s for one control step (0.2 rad: its tip moves
    # 0.25 m). A 5 cm post stands where the arm passes half-way, clear of where it is at
    # either control state: both states keep the clearance (1 cm here), the motion between
    # them hits the post, and the sampled motion is what the filter sees.
    import shapely
    from shapely import affinity

    q = preset("outstretched")
    vehicle = DiffDrive()
    controls = np.array([[0.0, 2.0]])
    states = simulate(vehicle, np.array([3.0, 3.0, 0.0, -0.1]), controls, 0.1)

    def placed(theta):
        shape = affinity.rotate(robot.footprint(q).polygon, theta, origin=(0, 0), use_radians=True)
        return affinity.translate(shape, 3.0, 3.0)

    ends = shapely.union(placed(states[0, 3]), placed(states[1, 3])).buffer(0.015)
    middle = placed(0.5 * (states[0, 3] + states[1, 3]))
    cells = [
        (row, col)
        for row in range(120)
        for col in range(120)
        if middle.contains(shapely.box(col * 0.05, row * 0.05, (col + 1) * 0.05, (row + 1) * 0.05))
        and not ends.intersects(
            shapely.box(col * 0.05, row * 0.05, (col + 1) * 0.05, (row + 1) * 0.05)
        )
    ]
    assert cells
    blocked = np.zeros((120, 120), dtype=bool)
    blocked[cells[0]] = True
    config = SafetyFilterConfig(clearance_m=0.01)
    safety = SafetyFilter(robot, OccupancyGrid(blocked, 0.05), config)
    assert safety.clearance(states, np.stack([q, q])).min() > config.clearance_m
    assert not safety.blocks(states, np.stack([q, q]))
    sampled, _ = motion_between(vehicle, states, controls, 0.1, 0.02, 0.02)
    assert safety.clearance(sampled, np.stack([q] * len(sampled))).min() < 0
    assert safety.blocks(sampled, np.stack([q] * len(sampled)))


def test_the_guarantee_between_samples_is_positive_for_every_preset(robot):
    from npfield_wb.footprint.arm_poses import ARM_PRESETS

    config = SafetyFilterConfig()
    for name in ARM_PRESETS:
        radius = robot.footprint(preset(name)).radius_m
        assert 0.02 < config.guaranteed_m(radius) < config.clearance_m


def test_clearing_whole_steps_by_their_ends_decides_as_sample_by_sample(robot):
    # Random motions near the obstacles of a generated map: with the samples' steps given,
    # the filter clears far steps from the grid bound at their two ends; its decisions must
    # be those of the check of every sample.
    grid = generate_map(5).window((7.0, 7.0), 100, 0.1)
    safety = SafetyFilter(robot, grid)
    vehicle = DiffDrive()
    rng = np.random.default_rng(8)
    from npfield_wb.maps.sdf import sample_free_near_obstacles

    near = sample_free_near_obstacles(grid, 60, rng, within_m=1.3, beyond_m=0.6)
    decisions = []
    for k in range(60):
        q = preset(("folded", "outstretched", "side")[k % 3])
        start = np.array([*near[k], rng.uniform(-1.0, 1.0), rng.uniform(-3, 3)])
        controls = np.column_stack([rng.uniform(-3, 3, 6), rng.uniform(-2, 2, 6)])
        states = simulate(vehicle, start, controls, 0.1)
        sampled, stage = motion_between(vehicle, states, controls, 0.1, 0.02, 0.02)
        arm = np.stack([q] * len(sampled))
        whole = safety.blocks(sampled, arm)
        assert safety.blocks(sampled, arm, stage) == whole
        decisions.append(whole)
    assert 10 < sum(decisions) < 50  # both answers occur, often


def test_a_pose_error_bound_widens_what_the_filter_keeps(robot, wall):
    # 0.07 m from the wall: clear of the 5 cm clearance, not once the pose may be 2 cm and
    # 0.01 rad off (0.02 + 0.57 x 0.01 m more for the folded arm).
    q = preset("folded")
    exact = WholeBodyDistance(robot, wall)
    front = exact.distance(np.array([[2.0, 1.5, 0.0]]), q).distance[0]
    x = 2.0 + front - 0.07
    states = np.array([[x - 0.3, 1.5, 0.0, 0.0], [x - 0.15, 1.5, 0.3, 0.0], [x, 1.5, 0.0, 0.0]])
    arm = np.stack([q] * 3)
    assert not SafetyFilter(robot, wall).blocks(states, arm)
    config = SafetyFilterConfig(pose_error_m=0.02, pose_error_rad=0.01)
    assert SafetyFilter(robot, wall, config).blocks(states, arm)
    with pytest.raises(InputError, match="pose_error_m"):
        SafetyFilterConfig(pose_error_m=-0.01)


def test_a_plan_a_wrong_potential_steers_into_a_wall_is_solved_again_for_the_path(robot):
    # A 1 m corridor (the folded robot is 0.69 m wide). The potential is the exact grid
    # potential of a map whose lower wall lies 0.3 m higher: it pushes the plan towards the
    # real upper wall, as a learned field that is wrong beside a wall does. The path runs
    # along the corridor's centre line.
    blocked = np.zeros((30, 100), dtype=bool)
    blocked[:5], blocked[15:] = True, True
    corridor = OccupancyGrid(blocked, 0.1)
    shifted = np.zeros_like(blocked)
    shifted[:8] = True
    q = preset("folded")
    wrong = GridPotentialProvider(robot, OccupancyGrid(shifted, 0.1), q[None])
    path = np.array([[0.8, 1.0], [9.0, 1.0]])
    exact = WholeBodyDistance(robot, corridor)
    outcome = {}
    for retry in (False, True):
        mpc = MPC(wrong, MPCConfig(tracking_retry=retry))
        safety = SafetyFilter(robot, corridor)
        state = np.array([0.8, 1.0, 0.0, 0.0])
        braked = tracking = 0
        closest = np.inf
        for _ in range(60):
            reference = reference_states(path, state[:2], 1.0, 0.1, 30)
            params = wrong.step_parameters(wrong.grid, state[[0, 1, 3]], [q] * 30)
            check = lambda s, k, f=safety: f.blocks(s, np.stack([q] * len(s)))  # noqa: E731
            plan = mpc.solve(state, reference, params, safety_check=check)
            braked += plan.braked
            tracking += plan.tracking
            assert not (plan.braked and plan.tracking)
            state = simulate(mpc.config.vehicle(), state, plan.controls[:1], 0.1)[-1]
            closest = min(closest, exact.distance(state[None, [0, 1, 3]], q).distance[0])
        outcome[retry] = (state[0], braked, tracking, closest)
    # Without the retry the wrong pull holds the robot at the wall, braking; with it the robot
    # drives on along the path, and neither run touches.
    assert outcome[False][2] == 0 and outcome[False][1] > 10
    assert outcome[True][2] > 0 and outcome[True][1] < outcome[False][1]
    assert outcome[True][0] > outcome[False][0] + 2.0
    assert min(outcome[False][3], outcome[True][3]) > 0
