"""Planar rigid motions (SE(2)): the one place base poses are applied to points.

A base pose is `(x, y, theta)`: world metres and radians, the base frame's origin and heading.
"""

from __future__ import annotations

import numpy as np


def wrap_angle(angle):
    """Angles wrapped to `[-pi, pi)`, same shape as `angle` (radians)."""
    return (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi


def rotation(theta):
    """`(..., 2, 2) float64` rotation matrices of headings `theta (...)` radians."""
    theta = np.asarray(theta, dtype=float)
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty((*theta.shape, 2, 2))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    return out


def transform_points(points: np.ndarray, pose) -> np.ndarray:
    """Base-frame points placed at base pose(s) in the world.

    Args:
        points: `(M, 2)` metres, base frame.
        pose: `(3,)` one pose, or `(N, 3)` many.

    Returns:
        `(M, 2)` for one pose, `(N, M, 2)` for many; world metres.
    """
    points = np.asarray(points, dtype=float)
    pose = np.asarray(pose, dtype=float)
    rot = rotation(pose[..., 2])  # (2, 2) or (N, 2, 2)
    return np.einsum("...ij,mj->...mi", rot, points) + pose[..., None, :2]


def between(a, b, step_m: float, step_rad: float) -> np.ndarray:
    """`(n, 3)` poses from `a (3,)` to `b (3,)`, `a` excluded and `b` included, at most `step_m`
    (metres) and `step_rad` apart: positions on the segment, headings turning the short way
    (not wrapped, continuing from `a`'s)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    turn = float(wrap_angle(b[2] - a[2]))
    dist = float(np.hypot(*(b[:2] - a[:2])))
    n = max(1, int(np.ceil(max(dist / step_m, abs(turn) / step_rad))))
    u = np.arange(1, n + 1) / n
    return np.column_stack([a[:2] + u[:, None] * (b[:2] - a[:2]), a[2] + u * turn])


def homogeneous(pose) -> np.ndarray:
    """`(4, 4) float64` world transform of the base frame at pose `(x, y, theta)` (z = 0)."""
    x, y, theta = (float(v) for v in pose)
    out = np.eye(4)
    out[:2, :2] = rotation(theta)
    out[:2, 3] = (x, y)
    return out
