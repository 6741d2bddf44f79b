"""Planar rigid motions (SE(2)): the one place base poses are applied to points.

A base pose is `(x, y, theta)`: world metres and radians, the base frame's origin and heading.
"""

from __future__ import annotations

import math

import numpy as np

from npfield_wb.errors import InputError


def as_poses(poses, what: str = "base poses") -> np.ndarray:
    """`poses` as `(N, 3) float64` (one `(3,)` pose becomes `(1, 3)`), checked: each row a
    finite `x, y` (metres) and `theta` (radians). `what` names them in the error.

    Raises:
        InputError: another shape, or a NaN or infinite value (the row is named).
    """
    try:
        array = np.atleast_2d(np.asarray(poses, dtype=float))
    except (TypeError, ValueError) as exc:
        raise InputError(f"{what} must be numbers x, y, theta: {exc}") from None
    if array.ndim != 2 or array.shape[1] != 3:
        raise InputError(f"{what} must be (N, 3) rows x, y, theta, got shape {array.shape}")
    bad = np.flatnonzero(~np.isfinite(array).all(axis=1))
    if len(bad):
        raise InputError(f"{what}: row {bad[0]} is {array[bad[0]].tolist()}, not finite")
    return array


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
