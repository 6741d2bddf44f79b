"""Reference states along a global path for the MPC's tracking cost."""

from __future__ import annotations

import numpy as np


def _arc_lengths(path: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]


def project_on_path(path: np.ndarray, point) -> float:
    """Arc length (metres) of the point of the polyline `(K, 2)` closest to `point`."""
    s = _arc_lengths(path)
    best, best_s = np.inf, 0.0
    for k in range(len(path) - 1):
        a, b = path[k], path[k + 1]
        ab = b - a
        denom = float(ab @ ab)
        t = 0.0 if denom == 0 else float(np.clip((np.asarray(point) - a) @ ab / denom, 0.0, 1.0))
        d = np.linalg.norm(a + t * ab - point)
        if d < best:
            best, best_s = d, s[k] + t * np.sqrt(denom)
    return best_s


def reference_states(
    path: np.ndarray, position, speed: float, dt: float, horizon: int, decel: float = 0.5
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
    """
    path = np.asarray(path, dtype=float)
    s_all = _arc_lengths(path)
    total = s_all[-1]
    s = project_on_path(path, position)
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
