"""Vehicle models for the MPC: state `(x, y, v, theta)`, RK4 integration, CasADi and numpy.

The functions take `ca.SX`/`ca.MX` or numpy values alike (they only use `casadi` operators that
also act on floats), so the solver and the simulator integrate the same equations.
"""

from __future__ import annotations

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
        return _vector([v * ca.cos(theta), v * ca.sin(theta), a, omega], state)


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
        return _vector(
            [v * ca.cos(theta), v * ca.sin(theta), a, v * ca.tan(delta) / self.wheelbase], state
        )


def _vector(items, like):
    if isinstance(like, (ca.SX, ca.MX, ca.DM)):
        return ca.vertcat(*items)
    return np.array([float(v) for v in items])


def rk4_step(model, state, control, dt: float):
    """One Runge-Kutta 4 step of `model` over `dt` seconds."""
    k1 = model.derivative(state, control)
    k2 = model.derivative(state + dt / 2 * k1, control)
    k3 = model.derivative(state + dt / 2 * k2, control)
    k4 = model.derivative(state + dt * k3, control)
    return state + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)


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
    states = [np.asarray(state, dtype=float)]
    h = dt / substeps
    for u in np.atleast_2d(controls):
        s = states[-1]
        for _ in range(substeps):
            s = rk4_step(model, s, np.asarray(u, dtype=float), h)
        states.append(s)
    return np.array(states)
