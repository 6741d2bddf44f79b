"""The MPC's settings: horizon, weights, bounds, the vehicle model, the QP solver, compilation."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.mpc.dynamics import Bicycle, DiffDrive

MODELS = ("diff_drive", "bicycle")
QP_SOLVERS = ("hpipm", "qrqp")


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
