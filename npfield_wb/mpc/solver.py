"""The MPC solver: the SQP's plan with the safety policy around it (a retry that tracks the
reference alone where the potential's plan is unsafe, braking, the fallback), warm-started.

The SQP itself is `mpc.sqp`; the settings `mpc.mpc_config`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.mpc.dynamics import motion_between, simulate
from npfield_wb.mpc.mpc_config import MPCConfig
from npfield_wb.mpc.providers import PotentialProvider, StepParameters
from npfield_wb.mpc.sqp import GaussNewtonSQP

__all__ = ["MPC", "MPCConfig", "Plan"]


@dataclass(frozen=True)
class Plan:
    """The outcome of one control step.

    Attributes:
        states: `(N + 1, 4)` planned states.
        controls: `(N, 2)` planned controls.
        success: whether every QP of the step was solved and the result is finite.
        fallback: whether the plan is the shifted previous one (or a stop) after a failure.
        solve_s: seconds the solver took.
        cost: objective value.
        iterations: SQP iterations taken.
        potential: `(N,)` the potential (unweighted) of planned states 1..N.
        braked: the plan ran into contact (`MPCConfig.contact_potential`, or the caller's
            safety check) and was replaced by braking.
        tracking: the solved plan was refused (the caller's safety check, or
            `MPCConfig.contact_potential`), and this is the step solved again without the
            potential, which the safety check cleared (`MPCConfig.tracking_retry`).
    """

    states: np.ndarray
    controls: np.ndarray
    success: bool
    fallback: bool
    solve_s: float
    cost: float
    iterations: int = 0
    potential: np.ndarray = field(default_factory=lambda: np.empty(0))
    braked: bool = False
    tracking: bool = False


class MPC:
    """Multiple-shooting NMPC solved by Gauss-Newton SQP (`mpc.sqp`), warm-started, with the
    safety policy around it.

    Args:
        provider: the obstacle potential.
        config: MPC settings.
    """

    def __init__(self, provider: PotentialProvider, config: MPCConfig | None = None):
        self.provider = provider
        self.config = config or MPCConfig()
        self.sqp = GaussNewtonSQP(provider, self.config)
        self._previous: Plan | None = None

    @property
    def qp_retries(self) -> int:
        """QPs HPIPM left unsolved and qrqp solved again."""
        return self.sqp.qp_retries

    def reset(self) -> None:
        self._previous = None

    def _initial_guess(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = self.config.horizon
        if self._previous is None:
            return np.tile(state, (n + 1, 1)), np.zeros((n, 2))
        prev = self._previous
        states = np.vstack([prev.states[1:], prev.states[-1:]])
        controls = np.vstack([prev.controls[1:], prev.controls[-1:]])
        states[0] = state
        return states, controls

    def solve(
        self,
        state,
        reference: np.ndarray,
        parameters: StepParameters,
        potential_scale: np.ndarray | None = None,
        safety_check: Callable[[np.ndarray, np.ndarray], bool] | None = None,
        check_step: tuple[float, float] = (0.02, 0.02),
        fault: str | None = None,
    ) -> Plan:
        """Plan from `state (4,)` along `reference (N + 1, 4)`.

        `potential_scale (N,)` multiplies the potential weight of states 1..N (default 1).
        `safety_check(states (M, 4), stage (M,) int)` is given the motion the robot will
        drive: the plan's controls simulated from `state` up to braking distance, then its
        first control followed by braking, each sampled at most `check_step` (metres,
        radians) apart (`mpc.dynamics.motion_between`; the first sample is `state`), with the
        stage each sample lies in; it says whether the motion comes too close to an obstacle
        (a `SafetyFilter`). Such a plan, like one that runs into `contact_potential`, is
        solved again without the potential (`MPCConfig.tracking_retry`; flagged `tracking`)
        and replaced by braking where the check refuses that plan too. Braking from `state`
        was itself checked as the last plan's first control followed by braking, so a robot
        that starts at rest is never sent into a motion it cannot stop clear of.

        On a solver failure, non-finite stage parameters (a provider gone wrong), a non-finite
        result or a blown budget the plan is the previous one shifted by a stage (or a stop
        when there is none), flagged `fallback`; never NaN. The fallback is checked by
        `safety_check` like any plan.

        `fault` injects a failure, for soak tests: `solver` (the QP fails) or `overrun` (the
        step runs past its budget) make this step fall back as such a step does.
        """
        c = self.config
        n = c.horizon
        state = np.asarray(state, dtype=float)
        reference = np.array(reference, dtype=float)
        if reference.shape != (n + 1, 4):
            raise InputError(f"reference must be ({n + 1}, 4), got {reference.shape}")
        stage = np.asarray(parameters.stage, dtype=float)
        if stage.shape != (n, self.provider.size):
            raise InputError(
                f"stage parameters must be ({n}, {self.provider.size}), got {stage.shape}"
            )
        # Unwrap the reference heading around the current one, so the cost sees the short way.
        # np.angle of the unit phasor, not `se2.wrap_angle`: the two differ in the last bit,
        # and the closed loop amplifies that into other runs.
        reference[:, 3] = state[3] + np.angle(np.exp(1j * (reference[:, 3] - state[3])))
        guess_x, guess_u = self._initial_guess(state)
        w0 = self.sqp.joined(guess_x, guess_u)
        scale = np.ones(n) if potential_scale is None else np.asarray(potential_scale, float)
        if scale.shape != (n,) or not np.all(np.isfinite(scale)) or np.any(scale < 0):
            raise InputError(f"potential_scale must be {n} finite values >= 0")
        p = np.concatenate([reference.ravel(), scale])
        rows = self._stage_rows(stage)
        if fault not in (None, "solver", "overrun"):
            raise InputError(f"unknown injected fault '{fault}' (known: solver, overrun)")
        start = time.perf_counter()
        p_dm = ca.DM(p)  # once: the parameters go to every call
        finite = bool(np.all(np.isfinite(stage)))
        ok, solution, cost, iterations, potential = False, None, math.nan, 0, None
        if finite and fault != "solver":
            try:
                lbw, ubw = self.sqp.bounds(state)
                w0 = np.clip(w0, lbw, ubw)
                solution, cost, iterations, ok, potential = self.sqp.iterate(
                    w0, p_dm, rows, lbw, ubw
                )
                ok = ok and bool(np.all(np.isfinite(solution)))
            except RuntimeError:
                ok = False
        elapsed = time.perf_counter() - start
        in_time = fault != "overrun" and (c.budget_s is None or elapsed <= c.budget_s)
        if ok and in_time:
            states, controls = self.sqp.split(solution)
            plan = Plan(states, controls, True, False, elapsed, cost, iterations, potential)
            unsafe = self._runs_into_contact(state, potential)
        else:
            plan = self._fallback(state, elapsed)
            unsafe = False
        if not unsafe and safety_check is not None:
            unsafe = self._drives_into(state, plan, safety_check, check_step)
        if (
            unsafe
            and safety_check is not None
            and plan.success
            and c.tracking_retry
            # Without a potential in the cost, solving again would give the same plan.
            and np.any(scale * plan.potential)
            and (c.budget_s is None or elapsed < c.budget_s)
        ):
            # The potential steered the plan into what the exact check refuses (a learned
            # field wrong by centimetres beside a wall): the same step solved again for the
            # reference alone, a path that was planned clear, and sent if the check clears it.
            start = time.perf_counter()
            untouched = ca.DM(np.concatenate([reference.ravel(), np.zeros(n)]))
            try:
                retry = self.sqp.iterate(w0, untouched, rows, lbw, ubw)
            except RuntimeError:
                retry = None
            elapsed += time.perf_counter() - start
            if retry is not None and retry[3] and np.all(np.isfinite(retry[0])):
                solution, cost, iterations, _, potential = retry
                states, controls = self.sqp.split(solution)
                tracking = Plan(
                    states, controls, True, False, elapsed, cost, iterations, potential, False, True
                )
                in_time = c.budget_s is None or elapsed <= c.budget_s
                if in_time and not self._drives_into(state, tracking, safety_check, check_step):
                    plan, unsafe = tracking, False
        if unsafe:
            braking = self._simulated(state, self._braking(state))
            plan = dataclasses.replace(plan, **braking, braked=True)
        if (plan.braked or plan.fallback) and finite:
            plan = dataclasses.replace(plan, potential=self._plan_potential(plan, rows))
        self._previous = plan
        return plan

    def _drives_into(self, state, plan: Plan, safety_check, check_step) -> bool:
        """Whether `safety_check` refuses the motion `plan` drives from `state`."""
        # What is checked is what the robot will drive: the controls simulated from the
        # state (a cut-short SQP's states need not satisfy the dynamics). A fallback (the
        # last plan, shifted) now reaches a stage further than was checked.
        vehicle, dt = self.config.vehicle(), self.config.dt
        controls = plan.controls[: self._braking_stages(state)]
        driven = simulate(vehicle, state, controls, dt)
        # The robot commits to the first control only. Should the next plan be refused, it
        # brakes from where that control leaves it, straight on (a refused plan's turn is
        # not driven): that motion has to be clear as well, so a plan that turns away
        # from a wall within braking distance is not taken at a speed that braking
        # straight on would carry into it.
        then = driven[1]
        braking = self._braking(then)[: self._braking_stages(then)]
        stop = np.vstack([controls[:1], braking])
        return any(
            safety_check(
                *motion_between(vehicle, simulate(vehicle, state, u, dt), u, dt, *check_step)
            )
            for u in (controls, stop)
        )

    def _plan_potential(self, plan: Plan, rows: np.ndarray) -> np.ndarray:
        """`(N,)` stage potentials of a plan the solver did not produce."""
        return self.provider.values(plan.states[1:, [0, 1, 3]], rows)

    @staticmethod
    def _stage_rows(stage: np.ndarray) -> np.ndarray:
        """`(N, size)` the parameters of states 1..N: stage k's for state k, the last stage's
        for state N."""
        return np.vstack([stage[1:], stage[-1:]])

    def _simulated(self, state: np.ndarray, controls: np.ndarray) -> dict:
        c = self.config
        return {"states": simulate(c.vehicle(), state, controls, c.dt), "controls": controls}

    def _fallback(self, state: np.ndarray, elapsed: float) -> Plan:
        if self._previous is not None and not self._previous.fallback:
            prev = self._previous
            controls = np.vstack([prev.controls[1:], np.zeros((1, 2))])
        else:
            controls = self._braking(state)
        return Plan(
            **self._simulated(state, controls),
            success=False,
            fallback=True,
            solve_s=elapsed,
            cost=math.nan,
        )

    def _braking(self, state: np.ndarray) -> np.ndarray:
        """`(N, 2)` controls that brake as hard as allowed until standing, then hold."""
        c = self.config
        lo, hi = (float(bound[0]) for bound in c.control_bounds)
        v = float(state[2])
        controls = np.zeros((c.horizon, 2))
        for k in range(c.horizon):
            a = min(max(-v / c.dt, lo), hi)
            controls[k, 0] = a
            v += a * c.dt
        return controls

    def _braking_stages(self, state: np.ndarray) -> int:
        """Stages ahead the robot can no longer avoid: those it needs to stop, and two more."""
        c = self.config
        return min(c.horizon, int(np.ceil(abs(state[2]) / c.a_max / c.dt)) + 2)

    def _runs_into_contact(self, state: np.ndarray, potential: np.ndarray) -> bool:
        """Whether the plan's states within braking distance climb past `contact_potential`
        above where the robot stands (by the last plan's forecast of this state)."""
        c = self.config
        if c.contact_potential is None or len(potential) == 0:
            return False
        prev = self._previous
        now = float(prev.potential[0]) if prev is not None and len(prev.potential) else 0.0
        ahead = float(potential[: self._braking_stages(state)].max())
        # The margin lets a robot already in contact move along the saturated potential.
        return ahead > max(c.contact_potential, now + 1.0)
