"""Nonlinear MPC: tracking cost plus obstacle potential, box constraints, warm starts.

The problem is solved by a Gauss-Newton SQP: the cost is a sum of squares (the weighted tracking
errors and controls, and `sqrt(w J + eps)` for the potential of each stage), so its Hessian is
approximated by `2 Jr' Jr`, which needs only first derivatives of the potential. The exact
Hessian of a network is what made exact-Hessian SQP slow (and indefinite); Gauss-Newton is
positive semi-definite by construction and cheap to evaluate.

The potential and its gradient at the stages' poses are inputs of the solver's functions: the
provider evaluates them for all stages at once (`PotentialProvider.values_and_gradients`), so
the generated code is the same for every provider, map and arm, and a network runs as a few
matrix products instead of generated code that spells out each of its multiply-adds.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import casadi as ca
import numpy as np

from npfield_wb.codegen import compile_function
from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.mpc.dynamics import Bicycle, DiffDrive, motion_between, rk4_function, simulate
from npfield_wb.mpc.providers import PotentialProvider, StepParameters
from npfield_wb.resources import cache_dir
from npfield_wb.se2 import wrap_angle

MODELS = ("diff_drive", "bicycle")
_EPS = 1e-3  # keeps sqrt(w J + eps) differentiable where J = 0
QP_SOLVERS = ("hpipm", "qrqp")
# HPIPM's "speed" mode: its fastest, "speed_abs", returns no multipliers, which the line search's
# penalty is set from. Unbounded variables (x, y, theta) get bounds of +-_HPIPM_INF on their
# step: with CasADi's default of 1e8 the complementarity of those far bounds kept HPIPM from
# converging on most QPs of a robot standing in front of a passage (docs/benchmarks.md, "Step
# time"), and a step of 1e4 m or rad is never taken. A QP it leaves unsolved, or whose step
# reaches those bounds, qrqp solves again.
_HPIPM_INF = 1e4
_HPIPM_OPTIONS = {"mode": "speed"}


@dataclass(frozen=True)
class MPCConfig:
    """Settings of the MPC.

    Attributes:
        horizon: stages (paper: 30).
        dt: seconds per stage.
        model: `diff_drive` (controls a, omega) or `bicycle` (a, delta).
        wheelbase: metres, for the bicycle.
        state_weights: `(x, y, v, theta)` weights of the squared tracking error.
        control_weights: weights of the squared controls `(a, omega)` (or `(a, delta)`). The
            turn rate's weight sets how much the robot weaves in the potential's ripples
            (tuning: docs/benchmarks.md, "The MPC").
        terminal_factor: the last stage's state weights are this many times larger.
        potential_weight: weight of J_o (potential units) in the cost. The potential steers
            (J_o climbs by two orders of magnitude over its last 0.2 m) without holding the
            robot out of passages that it passes with centimetres to spare; the safety filter
            catches what the weighted potential lets through.
        v_max: |v| bound, m/s (Husky: 1.0).
        omega_max: |omega| bound, rad/s (Husky: 2.0).
        a_max: |a| bound, m/s^2 (Husky: 3.0).
        delta_max: |delta| bound for the bicycle, rad.
        max_iter: Gauss-Newton SQP iterations per control step (warm-started, 1-2 suffice).
        qp_solver: `hpipm` (default): the structure-exploiting interior point of acados,
            with qrqp solving again any QP it leaves unsolved; `qrqp`: CasADi's active-set
            solver alone, about twice as slow on the 30-stage QP (docs/benchmarks.md,
            "Step time").
        line_search: `monotone` (default): steps of 1, 1/2, ... down to 1/128, the first
            that lowers the merit; a step that lowers it at none is rejected (on the first
            iteration the control step falls back). `take_last`: steps of 1, 1/2, 1/4 and
            1/8, else the last (1/8) all the same, which the qrqp solver needed in front of
            passages (docs/benchmarks.md, "Reliability", "The line search").
        step_tol: stop iterating once the largest step component is below this.
        budget_s: wall-clock budget of one solve, for real-time use: past it the step falls
            back. None (default): the step is bounded by `max_iter` alone, so a simulated run
            (tests, benchmarks) gives the same result however busy the machine is.
        contact_potential: a solved plan whose states within braking distance climb above
            this potential (and above the robot's own) is not sent: the robot brakes
            instead. The obstacle term is a finite cost that a strong enough pull (or a bad
            local solution) pays; this keeps the robot from paying it with a collision.
            Default: 85% of J_o's maximum `w1 pi` with the paper's w1 = 15 (40; with
            s = 0.1 m the potential 0.08 m from contact). None: send every solved plan.
        tracking_retry: where a solved plan is refused (by the caller's safety check, or by
            `contact_potential` when there is a safety check), solve the step again with the
            potential's weight at zero (the reference alone: a global path planned clear)
            and send that plan if the safety check clears it, before braking.
        compile: generate C code for the solver's functions and compile it (once per
            setting of this config, whatever the provider; cached on disk under
            `cache_dir`).
        cache_dir: folder for compiled code (None: `npfield_wb.resources.cache_dir()`).
    """

    horizon: int = 30
    dt: float = 0.1
    model: str = "diff_drive"
    wheelbase: float = 0.512
    state_weights: tuple[float, float, float, float] = (4.0, 4.0, 0.5, 0.5)
    control_weights: tuple[float, float] = (0.1, 1.0)
    terminal_factor: float = 4.0
    potential_weight: float = 0.25
    v_max: float = 1.0
    omega_max: float = 2.0
    a_max: float = 3.0
    delta_max: float = 0.6
    max_iter: int = 2
    qp_solver: str = "hpipm"
    line_search: str = "monotone"
    step_tol: float = 1e-3
    budget_s: float | None = None
    contact_potential: float | None = 0.85 * 15.0 * math.pi
    tracking_retry: bool = True
    compile: bool = False
    cache_dir: str | None = None

    def __post_init__(self):
        if self.model not in MODELS:
            raise InputError(f"unknown vehicle model '{self.model}' (known: {', '.join(MODELS)})")
        for name in ("horizon", "max_iter"):
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 1):
                raise InputError(f"MPC setting {name} must be a positive integer, got {value}")
        positive = ("dt", "wheelbase", "v_max", "omega_max", "a_max", "delta_max", "step_tol")
        require_positive(self, positive, "MPC")
        require_non_negative(self, ("terminal_factor", "potential_weight"), "MPC")
        for name, size in (("state_weights", 4), ("control_weights", 2)):
            weights = np.asarray(getattr(self, name), dtype=float).reshape(-1)
            if weights.shape != (size,) or not (np.isfinite(weights) & (weights >= 0)).all():
                raise InputError(
                    f"MPC setting {name} must be {size} finite numbers >= 0, got "
                    f"{getattr(self, name)}"
                )
        if self.qp_solver not in QP_SOLVERS:
            raise InputError(
                f"unknown QP solver '{self.qp_solver}' (known: {', '.join(QP_SOLVERS)})"
            )
        if self.line_search not in ("take_last", "monotone"):
            raise InputError(f"line_search is take_last or monotone, not '{self.line_search}'")
        if self.budget_s is not None and not self.budget_s >= 0:
            raise InputError(f"budget_s must be >= 0 or None, got {self.budget_s}")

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


def _values(dm: ca.DM) -> np.ndarray:
    """`(K,)` the entries of a CasADi vector (faster than `np.asarray` where it is dense)."""
    if dm.nnz() == dm.numel():
        return np.array(dm.nonzeros())
    return np.asarray(dm).ravel()  # structural zeros (a potential that is zero everywhere)


def backtrack(
    merit,
    w: np.ndarray,
    dw: np.ndarray,
    phi: float,
    min_alpha: float = 1 / 128,
    take_last: bool = False,
):
    """Backtracking line search: the first `alpha` of 1, 1/2, 1/4, ... (down to `min_alpha`)
    whose trial `w + alpha dw` has a merit below `phi` (docs/benchmarks.md, "Reliability",
    for why the steps go down to 1/128).

    `merit(trial)` returns the merit and anything the caller wants back for the accepted
    trial. Returns `(alpha, trial, extra)`, or None when no trial decreases the merit; with
    `take_last`, the last trial (`min_alpha`) instead, its merit already evaluated.
    """
    alpha = 1.0
    while True:
        trial = w + alpha * dw
        value, extra = merit(trial)
        if value <= phi or (take_last and alpha * 0.5 < min_alpha):
            return alpha, trial, extra
        alpha *= 0.5
        if alpha < min_alpha:
            return None


class MPC:
    """Multiple-shooting NMPC solved by Gauss-Newton SQP (qrqp QPs), warm-started.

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

        # The decision variables stage by stage, [x0 u0 x1 u1 ... x_N-1 u_N-1 x_N], and the
        # constraints the dynamics only (x0 is pinned by its bounds): the layout of an
        # optimal-control QP, which HPIPM solves by a Riccati recursion in time linear in N.
        w = ca.MX.sym("w", 6 * n + 4)
        X = ca.horzcat(*[w[6 * k : 6 * k + 4] for k in range(n + 1)])
        U = ca.horzcat(*[w[6 * k + 4 : 6 * k + 6] for k in range(n)])
        XR = ca.MX.sym("XR", 4, n + 1)
        # Per-stage factor on the potential weight (1 unless the caller relaxes it).
        potential_factor = ca.MX.sym("S", 1, n)
        p = ca.vertcat(ca.vec(XR), ca.vec(potential_factor))

        # Tracking residuals: sqrt-weighted state errors (heading wrapped) and controls.
        err = X - XR
        err = ca.vertcat(err[:3, :], ca.atan2(ca.sin(err[3, :]), ca.cos(err[3, :])))
        q = np.sqrt(np.asarray(c.state_weights, dtype=float))[:, None]
        weights = np.hstack([np.tile(q, (1, n)), q * np.sqrt(c.terminal_factor)])
        r = np.sqrt(np.asarray(c.control_weights, dtype=float))[:, None]
        tracking = ca.vertcat(ca.vec(ca.DM(weights) * err), ca.vec(ca.DM(np.tile(r, (1, n))) * U))

        # The potential of states 1..N (state 0 is fixed) and its gradient come in as inputs,
        # evaluated by the provider outside these functions (`PotentialProvider.
        # values_and_gradients`):
        # a network runs there as a few matrix products over all stages at once, where
        # generated code would spell out every multiply-add of every stage.
        poses = ca.vertcat(X[0, 1:], X[1, 1:], X[3, 1:])
        value = ca.MX.sym("J", 1, n)
        gradient = ca.MX.sym("dJ", 3, n)
        weight = c.potential_weight * potential_factor
        scaled = weight * value
        obstacle = ca.sqrt(scaled + _EPS)
        # d obstacle / d pose, held fixed while the Jacobian is formed from the pose map alone.
        slope = ca.MX.sym("slope", 3, n)
        obstacle_jacobian = ca.Function(
            "obstacle_jacobian", [slope], [ca.jacobian(ca.sum1(slope * poses).T, w)]
        )
        d_obstacle = obstacle_jacobian(ca.repmat(weight / (2 * obstacle), 3, 1) * gradient)

        residual = ca.vertcat(tracking, obstacle.T)
        jac = ca.vertcat(ca.jacobian(tracking, w), d_obstacle)
        cost = ca.sumsqr(tracking) + ca.sum2(scaled)
        g = ca.vec(step.map(n)(X[:, :n], U) - X[:, 1:])
        hessian = 2 * ca.mtimes(jac.T, jac)
        # The linearisation also gives the merit's terms at `w`, so an iteration needs no
        # separate merit call where it starts.
        linearise = ca.Function(
            "mpc_linearise",
            [w, p, value, gradient],
            [hessian, 2 * ca.mtimes(jac.T, residual), g, ca.jacobian(g, w), cost],
            ["w", "p", "J", "dJ"],
            ["H", "grad", "g", "A", "f"],
        )
        merit = ca.Function("mpc_merit", [w, p, value], [cost, g], ["w", "p", "J"], ["f", "g"])
        if c.compile:
            folder = Path(c.cache_dir) if c.cache_dir else cache_dir()
            linearise = compile_function(linearise, folder)
            merit = compile_function(merit, folder)
        self._linearise, self._merit = linearise, merit
        qp = {"h": hessian.sparsity(), "a": linearise.sparsity_out(3)}
        quiet = {"error_on_fail": False}
        self._qrqp = ca.conic(
            "mpc_qrqp", "qrqp", qp, {**quiet, "print_iter": False, "print_header": False}
        )
        self._qp = self._qrqp
        if c.qp_solver == "hpipm":
            structure = {"N": n, "nx": [4] * (n + 1), "nu": [2] * n + [0], "ng": [0] * (n + 1)}
            self._qp = ca.conic(
                "mpc_hpipm",
                "hpipm",
                qp,
                {**quiet, **structure, "inf": _HPIPM_INF, "hpipm": _HPIPM_OPTIONS},
            )
        lo_u, hi_u = c.control_bounds
        state_lo = np.array([-np.inf, -np.inf, -c.v_max, -np.inf])
        self._lbw = np.concatenate([np.tile(np.r_[state_lo, lo_u], n), state_lo])
        self._ubw = np.concatenate([np.tile(np.r_[-state_lo, hi_u], n), -state_lo])
        self._previous: Plan | None = None
        self.qp_retries = 0  # QPs HPIPM left unsolved and qrqp solved again

    def _states(self, w: np.ndarray) -> np.ndarray:
        """`(N + 1, 4)` the states of a vector of decision variables."""
        n = self.config.horizon
        return np.vstack([w[: 6 * n].reshape(n, 6)[:, :4], w[6 * n :]])

    def _split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`(states (N + 1, 4), controls (N, 2))` of a vector of decision variables."""
        n = self.config.horizon
        return self._states(w), w[: 6 * n].reshape(n, 6)[:, 4:].copy()

    @staticmethod
    def _joined(states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The decision variables of `states (N + 1, 4)` and `controls (N, 2)`."""
        return np.concatenate([np.hstack([states[:-1], controls]).ravel(), states[-1]])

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

    def _bounds(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # The control applied now must keep the speed in bounds whatever the later stages do:
        # a cut-short SQP can leave the plan's dynamics slightly inconsistent.
        c = self.config
        lbw, ubw = self._lbw.copy(), self._ubw.copy()
        lbw[:4] = ubw[:4] = state  # the initial state, whatever its speed
        k = 4
        lo = max(-c.a_max, (-c.v_max - state[2]) / c.dt)
        hi = min(c.a_max, (c.v_max - state[2]) / c.dt)
        lbw[k], ubw[k] = min(lo, hi), max(min(lo, hi), hi)
        return lbw, ubw

    def _stage_poses(self, w: np.ndarray) -> np.ndarray:
        """`(N, 3)` world `(x, y, theta)` of states 1..N of the decision variables `w`."""
        return self._states(w)[1:, [0, 1, 3]]

    def _iterate(
        self, w: np.ndarray, p: ca.DM, stage: np.ndarray, lbw: np.ndarray, ubw: np.ndarray
    ) -> tuple[np.ndarray, float, int, bool, np.ndarray]:
        """Gauss-Newton SQP from `w` with a backtracking line search on an L1 merit.

        `stage (N, size)`: the provider's parameters for states 1..N, row by row.

        A step whose line search finds no decrease of the merit is rejected: on the first
        iteration the step fails (the caller falls back), on a later one the last accepted
        iterate is returned.

        Returns the iterate, its cost, the iterations, success, and the iterate's stage
        potentials (the provider's, already evaluated at it).
        """
        c = self.config
        n = c.horizon
        provider = self.provider
        mu = 10.0
        iterations = 0
        for _ in range(c.max_iter):
            potential, slope = provider.values_and_gradients(self._stage_poses(w), stage)
            h, grad, g, a, f = self._linearise(w, p, potential.reshape(1, n), slope.T)
            f, g = _values(f)[0], _values(g)
            qp = {"h": h, "g": grad, "a": a, "lba": -g, "uba": -g, "lbx": lbw - w, "ubx": ubw - w}
            sol = self._qp(**qp)
            dw = _values(sol["x"])
            solved = self._qp.stats().get("success", False)
            if self._qp is not self._qrqp and not (solved and np.abs(dw).max() < _HPIPM_INF / 2):
                # The interior point ran out of iterations: the active-set solver instead.
                self.qp_retries += 1
                sol = self._qrqp(**qp)
                dw = _values(sol["x"])
                solved = self._qrqp.stats().get("success", False)
            if not solved:
                return w, f, iterations, False, potential
            mu = max(mu, 2.0 * float(np.max(np.abs(_values(sol["lam_a"])))))
            phi = f + mu * float(np.abs(g).sum())

            def merit(trial, mu=mu):
                pot_t = provider.values(self._stage_poses(trial), stage)
                f_t, g_t = (_values(v) for v in self._merit(trial, p, pot_t.reshape(1, n)))
                return float(f_t[0]) + mu * float(np.abs(g_t).sum()), (f_t, pot_t)

            if c.line_search == "monotone":
                found = backtrack(merit, w, dw, phi)
                if found is None:
                    return w, f, iterations, iterations > 0, potential
            else:
                # The last trial, 1/8 of the step, where the merit rose at every one.
                found = backtrack(merit, w, dw, phi, min_alpha=1 / 8, take_last=True)
            alpha, w, (f_trial, potential) = found
            f = float(f_trial[0])
            iterations += 1
            if alpha * float(np.max(np.abs(dw))) < c.step_tol:
                break
        return w, f, iterations, True, potential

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
        reference[:, 3] = state[3] + wrap_angle(reference[:, 3] - state[3])
        guess_x, guess_u = self._initial_guess(state)
        w0 = self._joined(guess_x, guess_u)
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
                lbw, ubw = self._bounds(state)
                w0 = np.clip(w0, lbw, ubw)
                solution, cost, iterations, ok, potential = self._iterate(w0, p_dm, rows, lbw, ubw)
                ok = ok and bool(np.all(np.isfinite(solution)))
            except RuntimeError:
                ok = False
        elapsed = time.perf_counter() - start
        in_time = fault != "overrun" and (c.budget_s is None or elapsed <= c.budget_s)
        if ok and in_time:
            states, controls = self._split(solution)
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
                retry = self._iterate(w0, untouched, rows, lbw, ubw)
            except RuntimeError:
                retry = None
            elapsed += time.perf_counter() - start
            if retry is not None and retry[3] and np.all(np.isfinite(retry[0])):
                solution, cost, iterations, _, potential = retry
                states, controls = self._split(solution)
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
