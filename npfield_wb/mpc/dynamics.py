"""Vehicle models for the MPC: state `(x, y, v, theta)`, RK4 integration, CasADi and numpy.

The functions take `ca.SX`/`ca.MX` or numpy values alike (they only use `casadi` operators that
also act on floats), so the solver and the simulator integrate the same equations.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import casadi as ca
import numpy as np

STATE = ("x", "y", "v", "theta")


@dataclass(frozen=True)
class DiffDrive:
    """Differential drive (unicycle) with acceleration input.

    Controls `(a, omega)`: longitudinal acceleration (m/s^2) and yaw rate (rad/s).
    """

    name: str = "diff_drive"
    controls: tuple[str, str] = ("a", "omega")

    def derivative(self, state, control):
        v, theta = state[2], state[3]
        a, omega = control[0], control[1]
        m = _math(state)
        return _vector([v * m.cos(theta), v * m.sin(theta), a, omega], state)

    def turn_rate_bound(self, speed, control) -> float:
        """The largest |yaw rate| (rad/s) under `control (2,)` at speeds up to `speed` m/s."""
        return abs(float(control[1]))


@dataclass(frozen=True)
class Bicycle:
    """Kinematic bicycle with acceleration and steering inputs.

    Controls `(a, delta)`: acceleration (m/s^2) and steering angle (rad).

    Attributes:
        wheelbase: metres (the Husky's 0.512 m by default).
    """

    wheelbase: float = 0.512
    name: str = "bicycle"
    controls: tuple[str, str] = ("a", "delta")

    def derivative(self, state, control):
        v, theta = state[2], state[3]
        a, delta = control[0], control[1]
        m = _math(state)
        return _vector(
            [v * m.cos(theta), v * m.sin(theta), a, v * m.tan(delta) / self.wheelbase], state
        )

    def turn_rate_bound(self, speed, control) -> float:
        """The largest |yaw rate| (rad/s) under `control (2,)` at speeds up to `speed` m/s."""
        return abs(float(speed) * math.tan(float(control[1]))) / self.wheelbase


def _math(like):
    """The module whose cos, sin and tan act on `like`: CasADi's for symbols, numpy's else
    (for a tuple of floats too, so that `simulate` rounds as `motion_between` does)."""
    return ca if isinstance(like, (ca.SX, ca.MX, ca.DM)) else np


def _vector(items, like):
    if isinstance(like, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(*items)
    if isinstance(like, tuple):
        return tuple(float(v) for v in items)
    if np.ndim(like) > 1:  # states as columns `(4, P)`
        return np.stack(np.broadcast_arrays(*items))
    return np.array([float(v) for v in items])


def rk4_step(model, state, control, dt: float):
    """One Runge-Kutta 4 step of `model` over `dt` seconds."""
    k1 = model.derivative(state, control)
    k2 = model.derivative(state + dt / 2 * k1, control)
    k3 = model.derivative(state + dt / 2 * k2, control)
    k4 = model.derivative(state + dt * k3, control)
    return state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


def _rk4_floats(model, state: tuple, control: tuple, dt: float) -> tuple:
    """`rk4_step` on a state of plain floats, with the same operations in the same order (so
    the same result to the bit), at a fraction of the cost of numpy on 4-vectors."""
    h = dt / 2
    k1 = model.derivative(state, control)
    k2 = model.derivative(tuple(s + h * k for s, k in zip(state, k1, strict=True)), control)
    k3 = model.derivative(tuple(s + h * k for s, k in zip(state, k2, strict=True)), control)
    k4 = model.derivative(tuple(s + dt * k for s, k in zip(state, k3, strict=True)), control)
    sixth = dt / 6
    return tuple(
        s + sixth * (((a + 2 * b) + 2 * c) + d)
        for s, a, b, c, d in zip(state, k1, k2, k3, k4, strict=True)
    )


def rk4_function(model, dt: float) -> ca.Function:
    """`x_next = f(x (4,), u (2,))` as an SX `casadi.Function`."""
    x = ca.SX.sym("x", 4)
    u = ca.SX.sym("u", 2)
    return ca.Function(
        f"{model.name}_rk4", [x, u], [rk4_step(model, x, u, dt)], ["x", "u"], ["x_next"]
    )


def simulate(
    model, state: np.ndarray, controls: np.ndarray, dt: float, substeps: int = 1
) -> np.ndarray:
    """Integrate a control sequence `(T, 2)` from `state (4,)`; returns states `(T + 1, 4)`."""
    s = tuple(float(v) for v in np.asarray(state, dtype=float))
    states = [s]
    h = dt / substeps
    for u in np.atleast_2d(np.asarray(controls, dtype=float)).tolist():
        u = tuple(u)
        for _ in range(substeps):
            s = _rk4_floats(model, s, u, h)
        states.append(s)
    return np.array(states)


def motion_between(
    model,
    states: np.ndarray,
    controls: np.ndarray,
    dt: float,
    step_m: float,
    step_rad: float,
    arm_m: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The continuous motion of a control sequence, sampled densely enough to check it.

    Step `k` goes from `states[k]` under `controls[k]` for `dt` seconds; it is sampled at
    `m_k + 1` times `tau = j dt / m_k` (`j = 0..m_k`), each state integrated from
    `states[k]` by one Runge-Kutta step of `tau` (so `tau = dt` gives `states[k + 1]` as
    `simulate` does). `m_k` is the least count for which, between neighbouring samples, the
    base travels at most `step_m` (its path, not only its chord: the speed changes linearly
    within a step, so `max(|v_k|, |v_k+1|) dt / m_k` bounds it) and turns at most `step_rad`
    (`model.turn_rate_bound`). Every point of the robot at most `r` metres from the base's
    vertical axis then moves at most `step_m + r step_rad` between neighbouring samples.

    With `arm_m (T,)`, the metres an arm point may move relative to the base during each step
    (the arm moving at a steady rate through the step), `m_k` also covers that motion: the
    base's travel and the arm's together stay within `step_m` between neighbouring samples,
    so the same bound holds for every point of the moving robot.

    Args:
        states: `(T + 1, 4)` the states of the sequence (`simulate`).
        controls: `(T, 2)` its controls.

    Returns:
        `(M, 4)` sampled states, in order (each step's first sample is the state it starts
        from, so the states between two steps appear twice: at the end of the one and the
        start of the next); `(M,) int` the step each sample belongs to.
    """
    states = np.atleast_2d(np.asarray(states, dtype=float))
    controls = np.atleast_2d(np.asarray(controls, dtype=float))
    if len(controls) == 0:
        return states[:1], np.zeros(1, dtype=int)
    speed = np.maximum(np.abs(states[:-1, 2]), np.abs(states[1:, 2]))
    turn = np.array([model.turn_rate_bound(v, u) for v, u in zip(speed, controls, strict=True)])
    travel = speed * dt if arm_m is None else speed * dt + np.asarray(arm_m, dtype=float)
    count = np.ceil(np.maximum(travel / step_m, turn * dt / step_rad)).astype(int)
    count = np.maximum(count, 1)
    step = np.repeat(np.arange(len(count)), count + 1)
    tau = (np.arange(len(step)) - np.repeat(np.cumsum(count + 1) - count - 1, count + 1)) * (
        dt / count[step]
    )
    sampled = rk4_step(model, states[step].T, controls[step].T, tau).T
    return sampled, step


def step_fractions(step: np.ndarray) -> np.ndarray:
    """`(M,)` where each sample of `motion_between` lies within its step: `j / m_k`, 0 at the
    state the step starts from, 1 at the state it ends in (`step (M,) int` as it gives it)."""
    step = np.asarray(step)
    starts = np.r_[0, np.flatnonzero(np.diff(step)) + 1]
    sizes = np.diff(np.r_[starts, len(step)])
    within = np.arange(len(step)) - np.repeat(starts, sizes)
    return within / np.repeat(np.maximum(sizes - 1, 1), sizes)
