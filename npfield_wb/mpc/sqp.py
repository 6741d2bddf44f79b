"""The MPC's optimal-control problem and its Gauss-Newton SQP.

The problem is solved by a Gauss-Newton SQP: the cost is a sum of squares (the weighted tracking
errors and controls, and `sqrt(w J + eps)` for the potential of each stage), so its Hessian is
approximated by `2 Jr' Jr`, which needs only first derivatives of the potential. The exact
Hessian of a network is what made exact-Hessian SQP slow (and indefinite); Gauss-Newton is
positive semi-definite by construction and cheap to evaluate.

The potential and its gradient at the stages' poses are inputs of the problem's functions: the
provider evaluates them for all stages at once (`PotentialProvider.values_and_gradients`), so
the generated code is the same for every provider, map and arm, and a network runs as a few
matrix products instead of generated code that spells out each of its multiply-adds.
"""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import numpy as np

from npfield_wb.codegen import compile_function
from npfield_wb.mpc.dynamics import rk4_function
from npfield_wb.mpc.mpc_config import MPCConfig
from npfield_wb.mpc.providers import PotentialProvider
from npfield_wb.resources import cache_dir

_EPS = 1e-3  # keeps sqrt(w J + eps) differentiable where J = 0
# HPIPM's "speed" mode: its fastest, "speed_abs", returns no multipliers, which the line search's
# penalty is set from. Unbounded variables (x, y, theta) get bounds of +-_HPIPM_INF on their
# step: with CasADi's default of 1e8 the complementarity of those far bounds kept HPIPM from
# converging on most QPs of a robot standing in front of a passage (docs/benchmarks.md, "Step
# time"), and a step of 1e4 m or rad is never taken. A QP it leaves unsolved, or whose step
# reaches those bounds, qrqp solves again.
_HPIPM_INF = 1e4
_HPIPM_OPTIONS = {"mode": "speed"}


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


class GaussNewtonSQP:
    """The multiple-shooting problem of one MPC and its Gauss-Newton SQP (qrqp or HPIPM QPs).

    Args:
        provider: the obstacle potential, evaluated at the stages' poses.
        config: MPC settings.
    """

    def __init__(self, provider: PotentialProvider, config: MPCConfig):
        self.provider = provider
        self.config = config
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
        self.linearise, self.merit = linearise, merit
        qp = {"h": hessian.sparsity(), "a": linearise.sparsity_out(3)}
        quiet = {"error_on_fail": False}
        self.qrqp = ca.conic(
            "mpc_qrqp", "qrqp", qp, {**quiet, "print_iter": False, "print_header": False}
        )
        self.qp = self.qrqp
        if c.qp_solver == "hpipm":
            structure = {"N": n, "nx": [4] * (n + 1), "nu": [2] * n + [0], "ng": [0] * (n + 1)}
            self.qp = ca.conic(
                "mpc_hpipm",
                "hpipm",
                qp,
                {**quiet, **structure, "inf": _HPIPM_INF, "hpipm": _HPIPM_OPTIONS},
            )
        lo_u, hi_u = c.control_bounds
        state_lo = np.array([-np.inf, -np.inf, -c.v_max, -np.inf])
        self.lbw = np.concatenate([np.tile(np.r_[state_lo, lo_u], n), state_lo])
        self.ubw = np.concatenate([np.tile(np.r_[-state_lo, hi_u], n), -state_lo])
        self.qp_retries = 0  # QPs HPIPM left unsolved and qrqp solved again

    def states(self, w: np.ndarray) -> np.ndarray:
        """`(N + 1, 4)` the states of a vector of decision variables."""
        n = self.config.horizon
        return np.vstack([w[: 6 * n].reshape(n, 6)[:, :4], w[6 * n :]])

    def split(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`(states (N + 1, 4), controls (N, 2))` of a vector of decision variables."""
        n = self.config.horizon
        return self.states(w), w[: 6 * n].reshape(n, 6)[:, 4:].copy()

    @staticmethod
    def joined(states: np.ndarray, controls: np.ndarray) -> np.ndarray:
        """The decision variables of `states (N + 1, 4)` and `controls (N, 2)`."""
        return np.concatenate([np.hstack([states[:-1], controls]).ravel(), states[-1]])

    def bounds(self, state: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # The control applied now must keep the speed in bounds whatever the later stages do:
        # a cut-short SQP can leave the plan's dynamics slightly inconsistent.
        c = self.config
        lbw, ubw = self.lbw.copy(), self.ubw.copy()
        lbw[:4] = ubw[:4] = state  # the initial state, whatever its speed
        k = 4
        lo = max(-c.a_max, (-c.v_max - state[2]) / c.dt)
        hi = min(c.a_max, (c.v_max - state[2]) / c.dt)
        lbw[k], ubw[k] = min(lo, hi), max(min(lo, hi), hi)
        return lbw, ubw

    def stage_poses(self, w: np.ndarray) -> np.ndarray:
        """`(N, 3)` world `(x, y, theta)` of states 1..N of the decision variables `w`."""
        return self.states(w)[1:, [0, 1, 3]]

    def iterate(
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
            potential, slope = provider.values_and_gradients(self.stage_poses(w), stage)
            h, grad, g, a, f = self.linearise(w, p, potential.reshape(1, n), slope.T)
            f, g = _values(f)[0], _values(g)
            qp = {"h": h, "g": grad, "a": a, "lba": -g, "uba": -g, "lbx": lbw - w, "ubx": ubw - w}
            sol = self.qp(**qp)
            dw = _values(sol["x"])
            solved = self.qp.stats().get("success", False)
            if self.qp is not self.qrqp and not (solved and np.abs(dw).max() < _HPIPM_INF / 2):
                # The interior point ran out of iterations: the active-set solver instead.
                self.qp_retries += 1
                sol = self.qrqp(**qp)
                dw = _values(sol["x"])
                solved = self.qrqp.stats().get("success", False)
            if not solved:
                return w, f, iterations, False, potential
            mu = max(mu, 2.0 * float(np.max(np.abs(_values(sol["lam_a"])))))
            phi = f + mu * float(np.abs(g).sum())

            def merit(trial, mu=mu):
                pot_t = provider.values(self.stage_poses(trial), stage)
                f_t, g_t = (_values(v) for v in self.merit(trial, p, pot_t.reshape(1, n)))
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
