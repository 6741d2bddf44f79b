"""Planar rigid motions (SE(2)): the one place base poses are applied to points.

A base pose is `(x, y, theta)`: world metres and radians, the base frame's origin and heading.
"""

from __future__ import annotations

import math

import numpy as np


def wrap_angle(angle):
    """Angles wrapped to `[-pi, pi)`, same shape as `angle` (radians); one number (a Python
    or NumPy float) gives a Python float."""
    if isinstance(angle, float):
        # The same IEEE arithmetic as NumPy's, without its overhead on one number: the
        # search calls this for every pose it bins.
        return (float(angle) + math.pi) % (2.0 * math.pi) - math.pi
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


def poses_between(
    poses, step_m: float, step_rad: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The poses along `poses (K, 3)` at most `step_m` (metres) and `step_rad` apart: between
    each two consecutive ones, positions on the segment and headings turning the short way
    (not wrapped, continuing from the first's), the first pose excluded and the second
    included.

    Returns:
        `(M, 3)` poses; `(M,) int` the segment `k` (from `poses[k]` to `poses[k + 1]`) of
        each; `(M,)` its fraction along the segment, in `(0, 1]`.
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    step = np.diff(poses, axis=0)
    turn = wrap_angle(step[:, 2])
    dist = np.hypot(step[:, 0], step[:, 1])
    count = np.maximum(1, np.ceil(np.maximum(dist / step_m, np.abs(turn) / step_rad))).astype(int)
    segment = np.repeat(np.arange(len(count)), count)
    fraction = (np.arange(len(segment)) - np.repeat(np.cumsum(count) - count, count) + 1) / count[
        segment
    ]
    out = np.empty((len(segment), 3))
    out[:, :2] = poses[segment, :2] + fraction[:, None] * step[segment, :2]
    out[:, 2] = poses[segment, 2] + fraction * turn[segment]
    return out, segment, fraction


def homogeneous(pose) -> np.ndarray:
    """`(4, 4) float64` world transform of the base frame at pose `(x, y, theta)` (z = 0)."""
    x, y, theta = (float(v) for v in pose)
    out = np.eye(4)
    out[:2, :2] = rotation(theta)
    out[:2, 3] = (x, y)
    return out
