"""Reference states along a global path for the MPC's tracking cost."""

from __future__ import annotations

import numpy as np


def _arc_lengths(path: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]


def project_on_path(path: np.ndarray, point) -> float:
    """Arc length (metres) of the point of the polyline `(K, 2)` closest to `point`."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return 0.0
    a, ab = path[:-1], np.diff(path, axis=0)
    denom = np.einsum("ij,ij->i", ab, ab)
    t = np.einsum("ij,ij->i", np.asarray(point, dtype=float) - a, ab)
    t = np.clip(np.divide(t, denom, out=np.zeros_like(t), where=denom > 0), 0.0, 1.0)
    d = np.linalg.norm(a + t[:, None] * ab - point, axis=1)
    k = int(np.argmin(d))  # the first of equally near segments, as a forward scan finds
    return float(_arc_lengths(path)[k] + t[k] * np.sqrt(denom[k]))


def lead_arc_length(
    previous: float, here: float, step_m: float, lead_m: float, hold: bool
) -> float:
    """Where along the path (metres) the next reference starts.

    It moves on by `step_m` from `previous` (back by `step_m` while `hold`), never behind the
    robot's own place `here` and never more than `lead_m` ahead of it.
    """
    moved = previous - step_m if hold else previous + step_m
    return float(np.clip(moved, here, here + max(lead_m, 0.0)))


def reference_states(
    path: np.ndarray,
    position,
    speed: float,
    dt: float,
    horizon: int,
    decel: float = 0.5,
    arc_length: float | None = None,
) -> np.ndarray:
    """`(horizon + 1, 4)` states `(x, y, v, theta)` ahead of the robot along the path.

    The reference moves at `speed` and slows to a stop at the goal with deceleration `decel`
    (m/s^2), so the MPC does not overshoot the last point.

    Args:
        path: `(K, 2)` metres, start to goal.
        position: `(2,)` current base position.
        speed: cruise speed, m/s.
        dt: seconds per stage.
        horizon: stages.
        decel: m/s^2.
        arc_length: where along the path (metres) the reference starts; None: at the
            point nearest `position`.
    """
    path = np.asarray(path, dtype=float)
    s_all = _arc_lengths(path)
    total = s_all[-1]
    s = project_on_path(path, position) if arc_length is None else float(arc_length)
    out = np.empty((horizon + 1, 4))
    for k in range(horizon + 1):
        remaining = total - s
        v = min(speed, np.sqrt(max(2 * decel * remaining, 0.0)))
        seg = min(np.searchsorted(s_all, s, side="right") - 1, len(path) - 2)
        seg = max(seg, 0)
        a, b = path[seg], path[seg + 1]
        length = s_all[seg + 1] - s_all[seg]
        t = 0.0 if length == 0 else (s - s_all[seg]) / length
        xy = a + t * (b - a)
        heading = np.arctan2(*(b - a)[::-1]) if length > 0 else 0.0
        out[k] = [xy[0], xy[1], v, heading]
        s = min(total, s + v * dt)
    return out


class PolylineReference:
    """The reference along a polyline path, step after step: it leads a robot that falls
    behind by up to `lead_m` (see `lead_arc_length`), and slows to the goal.

    Args:
        path: `(K, 2)` metres.
        speed: m/s.
        dt: seconds per stage.
        horizon: stages.
        lead_m: metres of path the reference may run ahead of the robot.
    """

    def __init__(self, path: np.ndarray, speed: float, dt: float, horizon: int, lead_m: float):
        self.path = np.asarray(path, dtype=float)
        self.speed, self.dt, self.horizon, self.lead_m = speed, dt, horizon, lead_m
        self._start_m = 0.0

    def next(self, state: np.ndarray, hold: bool = False) -> np.ndarray:
        """`(horizon + 1, 4)` reference states for the robot at `state (4,)`."""
        here = project_on_path(self.path, state[:2])
        self._start_m = lead_arc_length(
            self._start_m, here, self.speed * self.dt, self.lead_m, hold
        )
        return reference_states(
            self.path, state[:2], self.speed, self.dt, self.horizon, arc_length=self._start_m
        )
