"""The MPC: reaching a goal, box constraints, fallback, the closed loop and its outputs."""

import numpy as np
import pytest
from helpers import RecordingPotential, walled_map

from npfield_wb import InputError
from npfield_wb.control.arm_schedule import ArmSchedule
from npfield_wb.footprint import preset
from npfield_wb.maps import OccupancyGrid
from npfield_wb.mpc.dynamics import simulate
from npfield_wb.mpc.providers import ZeroPotential
from npfield_wb.mpc.reference import lead_arc_length, reference_states
from npfield_wb.mpc.solver import MPC, MPCConfig
from npfield_wb.sim.closed_loop import LoopConfig, run_closed_loop
from npfield_wb.sim.run_files import read_trajectory, write_run


def drive(mpc, state, path, steps, speed=0.8):
    provider = mpc.provider
    plans = []
    for _ in range(steps):
        ref = reference_states(path, state[:2], speed, mpc.config.dt, mpc.config.horizon)
        params = provider.step_parameters(None, state[[0, 1, 3]], np.zeros((mpc.config.horizon, 6)))
        plan = mpc.solve(state, ref, params)
        plans.append(plan)
        state = simulate(mpc.config.vehicle(), state, plan.controls[:1], mpc.config.dt)[-1]
        if np.linalg.norm(state[:2] - path[-1]) < 0.05 and abs(state[2]) < 0.05:
            break
    return state, plans


@pytest.mark.parametrize("model", ["diff_drive", "bicycle"])
def test_mpc_reaches_a_goal_in_free_space_within_its_bounds(model):
    config = MPCConfig(model=model)
    mpc = MPC(ZeroPotential(), config)
    path = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 3.0]])
    state, plans = drive(mpc, np.array([0.0, 0.0, 0.0, 0.0]), path, 200)
    assert np.linalg.norm(state[:2] - path[-1]) < 0.1
    lo, hi = config.control_bounds
    for plan in plans:
        assert plan.success and not plan.fallback
        assert np.all(plan.controls >= lo - 1e-6) and np.all(plan.controls <= hi + 1e-6)
        assert np.all(np.abs(plan.states[:, 2]) <= config.v_max + 1e-6)


def test_fallback_on_a_forced_solver_failure_never_sends_nan():
    # A budget of zero seconds: every solve is too late and must fall back.
    mpc = MPC(ZeroPotential(), MPCConfig(budget_s=0.0))
    path = np.array([[0.0, 0.0], [3.0, 0.0]])
    state = np.array([0.0, 0.0, 0.5, 0.0])
    _, plans = drive(mpc, state, path, 5)
    assert all(p.fallback and not p.success for p in plans)
    for plan in plans:
        assert np.all(np.isfinite(plan.controls)) and np.all(np.isfinite(plan.states))
    # With no good plan to shift, the fallback brakes to a stop.
    assert plans[0].controls[0, 0] < 0 and plans[0].states[-1, 2] == pytest.approx(0.0, abs=1e-9)


def test_arm_schedule_picks_the_last_entry_started():
    schedule = ArmSchedule(np.array([0.0, 2.0]), np.array([preset("folded"), preset("side")]))
    np.testing.assert_array_equal(schedule.at(1.99), preset("folded"))
    np.testing.assert_array_equal(schedule.at(2.0), preset("side"))
    with pytest.raises(InputError, match="start at 0"):
        ArmSchedule(np.array([1.0]), preset("folded")[None])


def test_closed_loop_in_free_space_writes_a_run(robot, tmp_path):
    blocked = np.zeros((80, 80), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    grid = OccupancyGrid(blocked, 0.1)
    run = run_closed_loop(
        grid,
        robot,
        ZeroPotential(),
        (1.5, 1.5, 0.0),
        (6.0, 5.0, 0.0),
        ArmSchedule.constant(preset("folded")),
        loop=LoopConfig(time_limit_s=30),
    )
    metrics = run.metrics()
    assert metrics["success"] and not metrics["collision"]
    assert metrics["min_clearance_m"] > 0.3
    assert metrics["path_length_m"] >= np.hypot(4.5, 3.5) - 0.1
    write_run(tmp_path, run, {"map": "free"})
    trajectory = read_trajectory(tmp_path)
    assert list(trajectory)[:11] == [
        "t",
        "x",
        "y",
        "theta",
        "v",
        "q1",
        "q2",
        "q3",
        "q4",
        "q5",
        "q6",
    ]
    assert len(trajectory["t"]) == len(run.times)
    np.testing.assert_allclose(trajectory["x"], run.states[:, 0], atol=1e-6)


def test_arm_schedule_reaches_the_trajectory_and_the_stages(robot):
    grid = walled_map()
    schedule = ArmSchedule(np.array([0.0, 1.0]), np.array([preset("folded"), preset("side")]))
    recording = RecordingPotential()
    run = run_closed_loop(
        grid,
        robot,
        recording,
        (1.0, 1.0, 0.0),
        (4.5, 1.0, 0.0),
        schedule,
        loop=LoopConfig(time_limit_s=20),
    )
    switch = np.flatnonzero(run.times >= 1.0 - 1e-9)[0]
    np.testing.assert_allclose(run.arm[:switch], preset("folded")[None].repeat(switch, 0))
    np.testing.assert_allclose(run.arm[switch], preset("side"))
    # At t = 0 the horizon (3 s) already shows the side arm from stage 10 on.
    first = recording.seen[0]
    np.testing.assert_array_equal(first[:10], np.tile(preset("folded"), (10, 1)))
    np.testing.assert_array_equal(first[10:], np.tile(preset("side"), (len(first) - 10, 1)))


def test_a_scheduled_arm_change_waits_until_the_arm_fits_where_the_robot_is(robot):
    # The robot starts with its centre 0.8 m from a wall; the arm held to the side (it
    # reaches 0.86 m left) is scheduled from 0.3 s, when the robot has not got away yet.
    blocked = np.zeros((50, 100), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    grid = OccupancyGrid(blocked, 0.1)
    schedule = ArmSchedule(np.array([0.0, 0.3]), np.array([preset("folded"), preset("side")]))
    run = run_closed_loop(
        grid,
        robot,
        ZeroPotential(),
        (2.0, 4.1, 0.0),
        (8.0, 2.0, 0.0),
        schedule,
        loop=LoopConfig(time_limit_s=30),
    )
    assert run.arm_holds > 0
    side = np.all(run.arm == preset("side"), axis=1)
    first = np.flatnonzero(side)[0]
    assert run.times[first] > 0.3  # held, then made
    assert run.clearance_m.min() > 0.04  # at no step the arm was put into the wall
    assert run.outcome == "reached"


def test_plan_command_writes_a_run(tmp_path):
    import json
    import subprocess
    import sys

    out = tmp_path / "run"
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "npfield_wb",
            "plan",
            "--generated",
            "3",
            "--potential",
            "none",
            "--time-limit",
            "30",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    for key in (
        "success",
        "collision",
        "min_clearance_m",
        "path_length_m",
        "smoothness",
        "aol",
        "time_s",
        "step_ms_median",
        "step_ms_p95",
        "solver_failures",
    ):
        assert key in data
    assert data["success"]
    assert (out / "trajectory.csv").exists() and (out / "run.png").exists()
    assert json.loads((out / "run.json").read_text())["metrics"]["success"]
    bad = subprocess.run(
        [sys.executable, "-m", "npfield_wb", "plan", "--generated", "3", "--start", "1,2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert bad.returncode == 2 and "--start must be three" in bad.stderr


def test_the_reference_leads_a_stalled_robot_and_backs_off_a_barrier():
    s, here = 0.0, 2.0
    for _ in range(30):  # the robot stands still at 2 m
        s = lead_arc_length(s, here, 0.06, 1.5, hold=False)
    assert s == pytest.approx(3.5)  # caught up with it, then 1.5 m ahead and no further
    s = lead_arc_length(s, here, 0.06, 1.5, hold=True)
    assert s == pytest.approx(3.44)
    assert lead_arc_length(2.01, here, 0.06, 1.5, hold=True) == pytest.approx(here)
    assert lead_arc_length(1.0, here, 0.06, 0.0, hold=False) == pytest.approx(here)


def test_the_line_search_rejects_a_step_that_does_not_decrease_the_merit():
    from npfield_wb.mpc.sqp import backtrack

    def merit(w):
        return float(np.sum((w - 1.0) ** 2)), None

    w = np.zeros(3)
    phi = merit(w)[0]
    # Downhill: the full step is taken.
    alpha, trial, _ = backtrack(merit, w, np.ones(3), phi)
    assert alpha == 1.0 and np.allclose(trial, 1.0)
    # Too long a step: halved until the merit falls.
    alpha, trial, _ = backtrack(merit, w, np.full(3, 3.0), phi)
    assert alpha == 0.5 and merit(trial)[0] < phi
    # Uphill: every trial down to the smallest raises the merit, and the step is rejected
    # (the default, MPCConfig(line_search="monotone"), then falls back; take_last takes 1/8).
    assert backtrack(merit, w, -np.ones(3), phi) is None
    # take_last's rule: the last trial all the same, each trial's merit evaluated once.
    trials = []

    def counted(w):
        trials.append(w)
        return merit(w)

    alpha, trial, _ = backtrack(counted, w, -np.ones(3), phi, min_alpha=1 / 8, take_last=True)
    assert alpha == 1 / 8 and np.allclose(trial, -1 / 8) and len(trials) == 4
    assert MPCConfig().line_search == "monotone"
    with pytest.raises(InputError, match="line_search"):
        MPCConfig(line_search="armijo")


def test_the_safety_check_sees_the_simulated_motion_not_the_planned_states():
    # One SQP iteration from a cold start: the plan's states satisfy only the linearised
    # dynamics. The check must be given the controls simulated from the state.
    mpc = MPC(ZeroPotential(), MPCConfig(max_iter=1))
    state = np.array([0.0, 0.0, 0.8, 0.0])
    path = np.array([[0.0, 0.0], [1.0, 1.5], [4.0, 2.0]])
    ref = reference_states(path, state[:2], 1.0, 0.1, 30)
    params = ZeroPotential().step_parameters(None, None, np.zeros((30, 6)))
    seen = []
    plan = mpc.solve(state, ref, params, safety_check=lambda s, k: seen.append((s, k)) or False)
    assert len(seen) == 2 and plan.success and not plan.braked
    driven, stage = seen[0]
    ends = np.flatnonzero(np.diff(np.r_[stage, -1]) != 0)  # the last sample of each stage
    simulated = simulate(mpc.config.vehicle(), state, plan.controls[: len(ends)], 0.1)
    assert np.array_equal(driven[ends], simulated[1:])
    assert np.abs(plan.states[1 : len(ends) + 1] - simulated[1:]).max() > 1e-4
    # Neighbouring samples are at most 2 cm and 0.02 rad apart.
    gaps = np.diff(driven, axis=0)
    assert np.all(np.hypot(gaps[:, 0], gaps[:, 1]) <= 0.02 + 1e-12)
    assert np.all(np.abs(gaps[:, 3]) <= 0.02 + 1e-12)


@pytest.mark.parametrize("model", ["diff_drive", "bicycle"])
def test_hpipm_solves_the_controllers_qps_at_least_as_well_as_qrqp(robot, model):
    # HPIPM needs the QP in stage order, qrqp takes any layout. Driven past a block with the
    # potential active, each step's QPs (both SQP iterations, full steps): HPIPM's solution
    # is feasible, and no worse than qrqp's wherever qrqp's is feasible. (qrqp has been seen
    # to report success with a bound broken by 0.07: docs/benchmarks.md, "Step time".)
    import casadi as ca

    from npfield_wb.mpc.provider_factory import make_provider

    blocked = np.zeros((40, 60), dtype=bool)
    blocked[[0, -1], :] = blocked[:, [0, -1]] = True
    blocked[14:26, 28:34] = True
    grid = OccupancyGrid(blocked, 0.1)
    provider = make_provider("grid", robot, grid, preset("folded")[None])
    mpc = MPC(provider, MPCConfig(model=model))
    assert mpc.config.qp_solver == "hpipm"
    n = mpc.config.horizon
    path = np.array([[0.8, 1.9], [5.2, 2.1]])
    state = np.array([0.8, 1.9, 0.0, 0.0])
    arm = np.tile(preset("folded"), (n, 1))

    def violation(x, a, g, lo, hi):
        return max(np.abs(a @ x + g).max(), (lo - x).max(), (x - hi).max())

    near, compared, worst = 0, 0, 0.0
    for _ in range(30):
        ref = reference_states(path, state[:2], 0.8, mpc.config.dt, n)
        params = provider.step_parameters(grid, state[[0, 1, 3]], arm)
        lbw, ubw = mpc.sqp.bounds(state)
        w = np.clip(mpc.sqp.joined(*mpc._initial_guess(state)), lbw, ubw)
        p = ca.DM(np.concatenate([ref.ravel(), np.ones(n)]))
        rows = mpc._stage_rows(params.stage)
        for _ in range(2):
            potential, slope = provider.values_and_gradients(mpc.sqp.stage_poses(w), rows)
            h, grad, g, a, _ = mpc.sqp.linearise(w, p, potential.reshape(1, n), slope.T)
            g = np.asarray(g).ravel()
            qp = {"h": h, "g": grad, "a": a, "lba": -g, "uba": -g, "lbx": lbw - w, "ubx": ubw - w}
            fast = np.asarray(mpc.sqp.qp(**qp)["x"]).ravel()
            if not mpc.sqp.qp.stats()["success"]:
                continue  # the controller then asks qrqp
            exact = np.asarray(mpc.sqp.qrqp(**qp)["x"]).ravel()
            H, G, A = np.array(h), np.array(grad).ravel(), np.array(a)

            def objective(x, H=H, G=G):
                return 0.5 * x @ H @ x + G @ x

            assert violation(fast, A, g, lbw - w, ubw - w) < 1e-8
            if violation(exact, A, g, lbw - w, ubw - w) < 1e-8:
                compared += 1
                assert objective(fast) <= objective(exact) + 1e-7
                worst = max(worst, float(np.abs(fast - exact).max()))
            near += bool(potential.max() > 1.0)
            w = w + fast
        plan = mpc.solve(state, ref, params)
        state = simulate(mpc.config.vehicle(), state, plan.controls[:1], mpc.config.dt)[-1]
    assert near > 10  # the potential shaped these QPs
    assert compared >= 50 and worst < 1e-4


@pytest.mark.parametrize(
    "change,needle",
    [
        # Before: taken, and every step then fell back with a zero command.
        ({"v_max": -1.0}, "v_max=-1"),
        ({"omega_max": float("nan")}, "omega_max=nan"),
        ({"potential_weight": -1.0}, "must be finite numbers >= 0, got potential_weight=-1.0"),
        ({"state_weights": (1.0, 1.0, float("nan"), 1.0)}, "state_weights must be 4 finite"),
        # Before: CasADi's own errors.
        ({"horizon": 2.5}, "horizon must be a positive integer"),
        ({"control_weights": (1.0,)}, "control_weights must be 2 finite numbers"),
        ({"model": "bicycle", "wheelbase": 0.0}, "wheelbase=0"),  # a ZeroDivisionError
        ({"dt": float("inf")}, "dt=inf"),
    ],
)
def test_mpc_settings_that_would_stop_or_break_the_controller_are_refused(change, needle):
    with pytest.raises(InputError, match=needle):
        MPCConfig(**change)
