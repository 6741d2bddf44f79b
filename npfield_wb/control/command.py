"""What one tick of the controller sends, and the statuses it may have."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from npfield_wb.mpc.solver import Plan

STATUSES = ("ok", "fallback", "braking", "reconfiguring", "reached", "stalled", "no_path")


@dataclass(frozen=True)
class Command:
    """What one tick of the controller sends.

    Attributes:
        v: speed to command, m/s (the speed the robot has at the end of the tick: the
            cmd_vel a differential-drive base takes).
        omega: yaw rate to command, rad/s.
        acceleration: m/s^2, the longitudinal acceleration of the tick.
        control: `(2,)` the MPC's own control of the tick (`(a, omega)`, or `(a, delta)` for
            the bicycle).
        arm: `(6,)` radians, the configuration the arm is to have now (along an arm motion,
            the interpolated one).
        horizon: `(N + 1, 4)` the planned states `(x, y, v, theta)` (empty when no plan was
            made this tick).
        status: `ok`; `fallback` (the solve failed: the shifted last plan, or braking);
            `braking` (the safety filter refused the plan); `reconfiguring` (the base holds
            while the arm moves); `reached` (the goal, to its tolerances: zero command);
            `stalled` (no progress after the last recovery: zero command); `no_path` (no
            goal, or no global path to it: zero command).
        plan: the MPC's plan of the tick (None without one).
        encode_s: seconds spent on the potential's parameters.
        step_s: seconds the tick took (wall clock), less the global planning it did (which
            a navigation stack runs beside the controller, as Nav2's planner server does;
            `Controller.global_time_s` sums it).
    """

    v: float
    omega: float
    acceleration: float
    control: np.ndarray
    arm: np.ndarray
    horizon: np.ndarray
    status: str
    plan: Plan | None = None
    encode_s: float = 0.0
    step_s: float = 0.0
