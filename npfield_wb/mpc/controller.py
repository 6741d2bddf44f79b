"""Nonlinear MPC: tracking cost plus obstacle potential, box constraints, warm starts."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.mpc.dynamics import Bicycle, DiffDrive, rk4_function, simulate
from npfield_wb.mpc.providers import PotentialProvider, StepParameters

MODELS = ("diff_drive", "bicycle")
_USABLE = ("solve_succeeded", "maximum_iterations_exceeded")


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the MPC.

    Attributes:
        horizon: stages (paper: 30).
        dt: seconds per stage.
        model: `diff_drive` (controls a, omega) or `bicycle` (a, delta).
        wheelbase: metres, for the bicycle.
        state_weights: `(x, y, v, theta)` weights of the squared tracking error.
        control_weights: weights of the squared controls.
        terminal_factor: the last stage's state weights are this many times larger.
        potential_weight: weight of J_o (potential units) in the cost.
        v_max: |v| bound, m/s (Husky: 1.0).
        omega_max: |omega| bound, rad/s (Husky: 2.0).
        a_max: |a| bound, m/s^2 (Husky: 3.0).
        delta_max: |delta| bound for the bicycle, rad.
        max_iter: SQP iterations per control step.
        budget_s: wall-clock budget of one solve; past it the plan is marked late.
    """

    horizon: int = 30
    dt: float = 0.1
    model: str = "diff_drive"
    wheelbase: float = 0.512
    state_weights: tuple[float, float, float, float] = (4.0, 4.0, 0.5, 0.5)
    control_weights: tuple[float, float] = (0.1, 0.1)
    terminal_factor: float = 4.0
    potential_weight: float = 1.0
    v_max: float = 1.0
    omega_max: float = 2.0
    a_max: float = 3.0
    delta_max: float = 0.6
    max_iter: int = 3
    budget_s: float = 0.1

    def __post_init__(self):
        if self.model not in MODELS:
            raise InputError(f"unknown vehicle model '{self.model}' (known: {', '.join(MODELS)})")
        if self.horizon <= 0 or self.dt <= 0:
            raise InputError("horizon and dt must be positive")

    def vehicle(self):
        return DiffDrive() if self.model == "diff_drive" else Bicycle(self.wheelbase)

    @property
    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        second = self.omega_max if self.model == "diff_drive" else self.delta_max
        hi = np.array([self.a_max, second])
        return -hi, hi


@dataclass(frozen=True)
class Plan:
    """The outcome of one control step.

    Attributes:
        states: `(N + 1, 4)` planned states.
        controls: `(N, 2)` planned controls.
        success: whether the solver converged (or stopped at its iteration cap without error).
        fallback: whether the plan is the shifted previous one (or a stop) after a failure.
        solve_s: seconds the solver took.
        cost: objective value.
    """

    states: np.ndarray
    controls: np.ndarray
    success: bool
    fallback: bool
    solve_s: float
    cost: float


class MPC:
    """Multiple-shooting NMPC solved by CasADi's SQP method (qrqp QPs), warm-started.

    Args:
        provider: the obstacle potential.
        config: MPC settings.
    """

    def __init__(self, provider: PotentialProvider, config: MPCConfig | None = None):
        self.provider = provider
        self.config = config or MPCConfig()
        c = self.config
        n = c.horizon
        step = rk4_function(c.vehicle(), c.dt)
        potential = provider.function()

        # Stage cost and dynamics as SX functions, mapped over the horizon in an MX graph.
        x = ca.SX.sym("x", 4)
        u = ca.SX.sym("u", 2)
        xr = ca.SX.sym("xr", 4)
        centre = ca.SX.sym("c", 2)
        p = ca.SX.sym("p", provider.size)
        err = x - xr
        err[3] = ca.atan2(ca.sin(err[3]), ca.cos(err[3]))
        q = ca.DM(c.state_weights)
        r = ca.DM(c.control_weights)
        pose = ca.vertcat(x[0] - centre[0], x[1] - centre[1], x[3])
        stage = ca.sum1(q * err**2) + ca.sum1(r * u**2) + c.potential_weight * potential(pose, p)
        stage_f = ca.Function("stage", [x, u, xr, centre, p], [stage])
        terminal_f = ca.Function(
            "terminal",
            [x, xr, centre, p],
            [c.terminal_factor * ca.sum1(q * err**2) + c.potential_weight * potential(pose, p)],
        )

        X = ca.MX.sym("X", 4, n + 1)
        U = ca.MX.sym("U", 2, n)
        x0 = ca.MX.sym("x0", 4)
        XR = ca.MX.sym("XR", 4, n + 1)
        C = ca.MX.sym("C", 2)
        P = ca.MX.sym("P", provider.size, n)
        cost = ca.sum2(stage_f.map(n)(X[:, :n], U, XR[:, :n], ca.repmat(C, 1, n), P))
        cost += terminal_f(X[:, n], XR[:, n], C, P[:, n - 1])
        dynamics = step.map(n)(X[:, :n], U) - X[:, 1:]
        g = ca.vertcat(X[:, 0] - x0, ca.vec(dynamics))
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        params = ca.vertcat(x0, ca.vec(XR), C, ca.vec(P))
        options = {
            "qpsol": "qrqp",
            "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
            "convexify_strategy": "eigen-clip",
            "max_iter": c.max_iter,
            "max_iter_ls": 10,
            "print_header": False,
            "print_iteration": False,
            "print_status": False,
            "print_time": False,
            "error_on_fail": False,
        }
        self.solver = ca.nlpsol(
            "mpc", "sqpmethod", {"x": w, "f": cost, "g": g, "p": params}, options
        )
        lo_u, hi_u = c.control_bounds
        state_lo = np.array([-np.inf, -np.inf, -c.v_max, -np.inf])
        state_hi = -state_lo
        self._lbw = np.concatenate([np.tile(state_lo, n + 1), np.tile(lo_u, n)])
        self._ubw = np.concatenate([np.tile(state_hi, n + 1), np.tile(hi_u, n)])
        self._previous: Plan | None = None
        self._lam_g = None

    def reset(self) -> None:
        self._previous = None
        self._lam_g = None

    def _initial_guess(
        self, state: np.ndarray, reference: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        n = self.config.horizon
        if self._previous is None:
            states = np.tile(state, (n + 1, 1))
            return states, np.zeros((n, 2))
        prev = self._previous
        states = np.vstack([prev.states[1:], prev.states[-1:]])
        controls = np.vstack([prev.controls[1:], prev.controls[-1:]])
        states[0] = state
        return states, controls

    def solve(self, state, reference: np.ndarray, parameters: StepParameters) -> Plan:
        """Plan from `state (4,)` along `reference (N + 1, 4)`.

        On a solver failure, a non-finite result or a blown budget the plan is the previous one
        shifted by a stage (or a stop when there is none), flagged `fallback`; never NaN.
        """
        c = self.config
        n = c.horizon
        state = np.asarray(state, dtype=float)
        reference = np.array(reference, dtype=float)
        if reference.shape != (n + 1, 4):
            raise InputError(f"reference must be ({n + 1}, 4), got {reference.shape}")
        # Unwrap the reference heading around the current one, so the cost sees the short way.
        reference[:, 3] = state[3] + np.angle(np.exp(1j * (reference[:, 3] - state[3])))
        guess_x, guess_u = self._initial_guess(state, reference)
        w0 = np.concatenate([guess_x.ravel(), guess_u.ravel()])
        p = np.concatenate(
            [
                state,
                reference.ravel(),
                parameters.center,
                np.asarray(parameters.stage, dtype=float).ravel(),
            ]
        )
        args = {"x0": w0, "p": p, "lbx": self._lbw, "ubx": self._ubw, "lbg": 0.0, "ubg": 0.0}
        if self._lam_g is not None:
            args["lam_g0"] = self._lam_g
        start = time.perf_counter()
        try:
            result = self.solver(**args)
            solution = np.asarray(result["x"]).ravel()
            ok = bool(np.all(np.isfinite(solution)))
            stats = self.solver.stats()
            status = stats.get("return_status", "")
            # An SQP step cut short at its iteration cap is a usable (real-time) iterate.
            ok = ok and (stats.get("success", False) or status.lower() in _USABLE)
            cost = float(result["f"])
        except RuntimeError:
            ok, solution, cost = False, None, math.nan
        elapsed = time.perf_counter() - start
        if ok and elapsed <= c.budget_s:
            states = solution[: 4 * (n + 1)].reshape(n + 1, 4)
            controls = solution[4 * (n + 1) :].reshape(n, 2)
            self._lam_g = np.asarray(result["lam_g"]).ravel()
            plan = Plan(states, controls, True, False, elapsed, cost)
        else:
            plan = self._fallback(state, elapsed)
        self._previous = plan
        return plan

    def _fallback(self, state: np.ndarray, elapsed: float) -> Plan:
        n = self.config.horizon
        self._lam_g = None
        if self._previous is not None and not self._previous.fallback:
            prev = self._previous
            controls = np.vstack([prev.controls[1:], np.zeros((1, 2))])
        else:
            # A stop: brake as hard as allowed until standing, then hold.
            lo, hi = self.config.control_bounds
            dt = self.config.dt
            v = state[2]
            controls = np.zeros((n, 2))
            for k in range(n):
                controls[k, 0] = np.clip(-v / dt, lo[0], hi[0])
                v += controls[k, 0] * dt
        states = simulate(self.config.vehicle(), state, controls, self.config.dt)
        return Plan(states, controls, False, True, elapsed, math.nan)
