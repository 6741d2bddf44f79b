"""SE(2) paths tracked by the closed loop: timing, reverse and rotations, recovery."""

import math

import numpy as np
import pytest

from npfield_wb import InputError
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.control.controller import Controller
from npfield_wb.footprint import WholeBodyRobot, preset
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.dynamics import simulate
from npfield_wb.mpc.grid_provider import GridPotentialProvider
from npfield_wb.mpc.providers import ZeroPotential
from npfield_wb.mpc.safety_filter import SafetyFilter
from npfield_wb.mpc.solver import MPC, MPCConfig
from npfield_wb.mpc.timed_path import TimedPath, TimedPathConfig, TimedPathReference
from npfield_wb.planning.global_path import GlobalPathConfig
from npfield_wb.se2 import wrap_angle
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop


def test_rotation_in_place_holds_the_position_and_reverse_drives_backwards():
    # Forward 1 m, turn a quarter in place, back up 1 m along -y.
    poses = np.array(
        [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 0.0, math.pi / 2], [1.0, -1.0, math.pi / 2]]
    )
    direction = np.array([0, 1, 0, -1])
    path = TimedPath(poses, direction, TimedPathConfig(speed=0.5, turn_rate=0.5, decel=0.5))
    t_turn = path.times[1:3]
    assert t_turn[1] - t_turn[0] == pytest.approx((math.pi / 2) / 0.5)
    mid = path.pose_at(t_turn.mean())
    np.testing.assert_allclose(mid[:2], [1.0, 0.0])
    assert mid[2] == pytest.approx(math.pi / 4)
    reference = path.reference(t_turn[1] + 0.5, 0.1, 10)
    assert np.all(reference[:, 2] < 0)  # reversing
    assert np.all(reference[1:, 1] < 0)  # along -y while facing +y
    # The reference stands at the cusp (end of the forward part) and at the goal.
    assert path.reference(t_turn[0], 0.1, 1)[0, 2] == pytest.approx(0.0)
    assert path.reference(path.duration_s, 0.1, 3)[:, 2] == pytest.approx(0.0)


def test_progress_never_runs_backwards_and_the_lead_is_bounded():
    poses = np.column_stack([np.linspace(0, 3, 31), np.zeros(31), np.zeros(31)])
    path = TimedPath(poses, np.r_[0, np.ones(30)], TimedPathConfig(speed=0.5, lead_s=1.0))
    follower = TimedPathReference(path, 0.1, 5)
    stuck = np.array([0.2, 0.0, 0.0, 0.0])
    firsts = [follower.next(stuck)[0, 0] for _ in range(40)]
    assert np.all(np.diff(firsts) >= -1e-12)
    # The robot stays at 0.2 m: the reference goes no more than lead_s (0.5 m) beyond it.
    assert max(firsts) <= 0.2 + 0.5 + 1e-9


def turn_then_drive(turn: float = 0.8) -> TimedPath:
    """A rotation in place of `turn` radians at the origin, then 1 m straight ahead, then 0.5 m
    back (a cusp at the end of the forward part)."""
    k = 8
    theta = np.linspace(0.0, turn, k + 1)
    ahead = np.linspace(0.0, 1.0, 11)[1:]
    back = np.linspace(1.0, 0.5, 6)[1:]
    poses = np.vstack(
        [
            np.column_stack([np.zeros(k + 1), np.zeros(k + 1), theta]),
            np.column_stack([ahead * math.cos(turn), ahead * math.sin(turn), np.full(10, turn)]),
            np.column_stack([back * math.cos(turn), back * math.sin(turn), np.full(5, turn)]),
        ]
    )
    direction = np.r_[np.zeros(k + 1), np.ones(10), -np.ones(5)].astype(int)
    return TimedPath(poses, direction, TimedPathConfig())


def test_the_reference_waits_at_the_end_of_the_rotation_a_path_starts_with():
    path = turn_then_drive()
    np.testing.assert_array_equal(path.holds, [8])  # the rotation's end; the cusp is none
    follower = TimedPathReference(path, 0.1, 30)

    def along(ref):
        return ref[:, 0] * math.cos(0.8) + ref[:, 1] * math.sin(0.8)

    # The robot turns slowly (0.2 rad/s, the schedule's rate is 0.8): for all of its 3 s the
    # whole horizon turns in place.
    for heading in np.arange(1, 31) * 0.02:
        ref = follower.next(np.array([0.0, 0.0, 0.0, heading]))
        np.testing.assert_allclose(ref[:, :3], 0.0, atol=1e-12)
        assert ref[-1, 3] == pytest.approx(0.8)
    # Turned to within the tolerance: the horizon drives on.
    ref = follower.next(np.array([0.0, 0.0, 0.0, 0.7]))
    assert along(ref)[-1] > 0.5 and np.all(np.diff(along(ref)[:10]) > 0)
    # A rotation within the heading tolerance, or one after a drive, is no hold.
    assert len(turn_then_drive(0.1).holds) == 0
    later = TimedPath(path.poses[::-1].copy(), np.r_[0, -np.ones(15), np.zeros(8)], path.config)
    assert len(later.holds) == 0


def test_a_robot_that_comes_no_closer_to_a_hold_is_let_go_after_the_patience():
    path = turn_then_drive()
    follower = TimedPathReference(path, 0.1, 30)
    short = np.array([0.0, 0.0, 0.0, 0.5])  # 0.3 rad short of the rotation's end, standing
    refs = [follower.next(short) for _ in range(40)]
    still = [bool(np.allclose(r[:, :3], 0.0, atol=1e-12)) for r in refs]
    at_hold = [s and r[0, 3] == pytest.approx(0.8) for s, r in zip(still, refs, strict=True)]
    # The horizon turns in place until it stands at the hold, waits there the patience's 1 s
    # (the step it arrives, then 10), then goes on from the hold at its own pace: its start a
    # step past it.
    first = still.index(False)
    assert all(still[:first]) and not any(still[first:])
    assert sum(at_hold) == 1 + round(path.config.hold_patience_s / 0.1)
    np.testing.assert_allclose(refs[first][0, :2], 0.06 * np.array([math.cos(0.8), math.sin(0.8)]))


def test_the_mpc_turns_in_place_before_it_drives_a_path_that_starts_with_a_rotation():
    path = turn_then_drive(math.pi / 2)
    mpc = MPC(ZeroPotential(), MPCConfig())
    follower = TimedPathReference(path, mpc.config.dt, mpc.config.horizon)
    state, drifts = np.zeros(4), []
    for _ in range(60):
        reference = follower.next(state)
        params = mpc.provider.step_parameters(None, state[[0, 1, 3]], np.zeros((30, 6)))
        plan = mpc.solve(state, reference, params)
        state = simulate(mpc.config.vehicle(), state, plan.controls[:1], mpc.config.dt)[-1]
        if abs(wrap_angle(state[3] - math.pi / 2)) > path.config.hold_tolerance_rad:
            drifts.append(np.hypot(state[0], state[1]))
    assert drifts and max(drifts) < 0.02  # it stood while it turned
    assert state[1] > 0.3  # then drove on along +y


def test_the_stage_clearance_is_the_smaller_of_the_poses_around_it():
    poses = np.column_stack([np.linspace(0, 1, 11), np.zeros(11), np.zeros(11)])
    clearance = np.linspace(1.0, 0.0, 11)  # closing in on something at x = 1
    path = TimedPath(poses, np.r_[0, np.ones(10)], TimedPathConfig(speed=0.5), clearance)
    t = path.times[3] + 0.5 * (path.times[4] - path.times[3])
    assert path.clearance_at(np.array([t]))[0] == pytest.approx(clearance[4])
    assert path.clearance_at(np.array([1e9]))[0] == pytest.approx(0.0)  # past the end: the end
    unknown = TimedPath(poses, np.r_[0, np.ones(10)], TimedPathConfig(speed=0.5))
    assert np.isinf(unknown.clearance_at(np.array([t]))).all()
    with pytest.raises(InputError, match="clearance"):
        TimedPath(poses, np.r_[0, np.ones(10)], TimedPathConfig(), clearance[:5])


def door_map() -> OccupancyGrid:
    occ = np.zeros((40, 60), dtype=bool)
    occ[0, :] = occ[-1, :] = occ[:, 0] = occ[:, -1] = True
    occ[:, 30:32] = True
    occ[15:27, 30:32] = False  # a 1.2 m door
    return OccupancyGrid(occ, 0.1, name="door")


def door_run(loop: LoopConfig, robot: WholeBodyRobot | None = None):
    """The folded robot through `door_map`'s door, no potential, from (1.4, 2.1, 0) to
    (4.6, 2.1, 0)."""
    return run_closed_loop(
        door_map(),
        robot or WholeBodyRobot(),
        ZeroPotential(),
        np.array([1.4, 2.1, 0.0]),
        np.array([4.6, 2.1, 0.0]),
        ArmSchedule.constant(preset("folded")),
        MPCConfig(),
        loop,
    )


def test_the_se2_stack_passes_the_door_and_reaches_the_goal_heading():
    robot = WholeBodyRobot()
    goal = np.array([4.6, 2.1, math.pi / 2])
    run = run_closed_loop(
        door_map(),
        robot,
        ZeroPotential(),
        np.array([1.4, 2.1, -math.pi / 2]),
        goal,
        ArmSchedule.constant(preset("folded")),
        MPCConfig(),
        LoopConfig(global_path=GlobalPathConfig(planner="hybrid_astar"), time_limit_s=60),
    )
    assert run.outcome == "reached" and run.success
    end = run.states[-1]
    assert np.hypot(*(end[:2] - goal[:2])) <= 0.1
    assert abs(wrap_angle(end[3] - goal[2])) <= 0.15
    assert run.clearance_m.min() > 0
    assert run.global_time_s > 0


def test_a_stall_triggers_recoveries_then_ends_the_run():
    # A progress threshold no robot meets: every window is a stall.
    run = door_run(
        LoopConfig(progress_m=100.0, progress_rad=100.0, progress_window_s=1.0, max_recoveries=2)
    )
    assert run.recoveries == 2 and run.outcome == "stalled" and not run.success
    assert run.times[-1] == pytest.approx(3.0, abs=0.11)
    # The second recovery backs up (the space behind the robot is free): it drives backwards.
    assert run.backups == 1
    after = run.states[run.times >= 2.0]
    assert np.any(after[:, 2] < -0.05) and after[-1, 0] < after[0, 0] - 0.05


def test_the_path_is_planned_again_at_the_replanning_period():
    run = door_run(
        LoopConfig(
            global_path=GlobalPathConfig(planner="hybrid_astar"),
            replan_period_s=2.0,
            time_limit_s=60,
        )
    )
    assert run.outcome == "reached" and run.clearance_m.min() > 0
    # One plan at the start, then one every 2 s of the run (none during the last part).
    assert run.replans == pytest.approx(run.times[-1] // 2.0, abs=1) and run.replans >= 2
    with pytest.raises(InputError, match="replan_period_s"):
        LoopConfig(replan_period_s=0.0)


def test_after_each_recovery_the_potential_is_off_for_clear_potential_s(monkeypatch, robot):
    # A progress threshold no robot meets: a recovery at 3 s of simulated time (and at 6 s,
    # should the run last). The stages' potential weights the controller hands the MPC are
    # recorded at every step.
    scales = []
    solve = MPC.solve

    def recording(self, state, reference, parameters, potential_scale=None, *args, **kwargs):
        scales.append(np.array(potential_scale))
        return solve(self, state, reference, parameters, potential_scale, *args, **kwargs)

    monkeypatch.setattr(MPC, "solve", recording)
    folded = preset("folded")
    grid = door_map()
    runs = {}
    for clear_s in (0.0, 1.0):
        scales.clear()
        runs[clear_s] = run_closed_loop(
            grid,
            robot,
            GridPotentialProvider(robot, grid, folded[None]),
            np.array([1.4, 2.1, 0.0]),
            np.array([4.6, 2.1, 0.0]),
            ArmSchedule.constant(folded),
            MPCConfig(),
            LoopConfig(
                progress_m=100.0,
                progress_rad=100.0,
                progress_window_s=3.0,
                max_recoveries=2,
                clear_potential_s=clear_s,
            ),
        )
        runs[clear_s] = (runs[clear_s], np.array(scales))
    for clear_s, (run, weights) in runs.items():
        assert run.recoveries >= 1 and len(weights) > 40
        assert run.motion_clearance_m.min() > 0
        off = np.all(weights == 0, axis=1)
        # Steps 30-39 (and 60-69) follow a recovery: t = 3.0-3.9 s (and 6.0-6.9 s).
        cleared = np.zeros(len(weights), dtype=bool)
        cleared[30:40] = cleared[60:70] = clear_s > 0
        np.testing.assert_array_equal(off, cleared)
        assert np.all(weights[~cleared] > 0)
    with pytest.raises(InputError, match="clear_potential_s"):
        LoopConfig(clear_potential_s=-1.0)


def test_after_a_braking_step_the_reference_restarts_at_the_robot(monkeypatch, robot):
    # The safety filter refuses every motion for 2 s of the run, so the robot brakes there;
    # what the controller asks of the path follower, and what the MPC returned, is recorded.
    holds, braked, times = [], [], []
    follow, solve, blocks = TimedPathReference.next, MPC.solve, SafetyFilter.blocks

    def following(self, state, hold=False):
        holds.append(hold)
        return follow(self, state, hold)

    def solving(self, *args, **kwargs):
        plan = solve(self, *args, **kwargs)
        braked.append(plan.braked)
        return plan

    def refusing(self, states, *args, **kwargs):
        return 2.0 <= times[-1] < 4.0 or blocks(self, states, *args, **kwargs)

    monkeypatch.setattr(TimedPathReference, "next", following)
    monkeypatch.setattr(MPC, "solve", solving)
    monkeypatch.setattr(SafetyFilter, "blocks", refusing)
    step = Controller.step

    def stepping(self, pose, v, t, fault=None):
        times.append(t)
        return step(self, pose, v, t, fault)

    monkeypatch.setattr(Controller, "step", stepping)
    run = door_run(
        LoopConfig(global_path=GlobalPathConfig(planner="hybrid_astar"), time_limit_s=60), robot
    )
    assert run.outcome == "reached"
    assert sum(braked) >= 15 and len(holds) == len(braked)
    # The first step holds nothing; each later one holds exactly when the step before braked.
    assert holds == [False] + braked[:-1]
