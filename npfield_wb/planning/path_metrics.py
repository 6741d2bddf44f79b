"""Path metrics as Bench-MR defines them."""

from __future__ import annotations

import numpy as np


def path_length(points: np.ndarray) -> float:
    """Sum of segment lengths of `(N, 2)` points, metres."""
    points = np.asarray(points, dtype=float)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


def smoothness(points: np.ndarray) -> float:
    """OMPL's `PathGeometric::smoothness`: the sum over consecutive triples of
    `[2 (pi - angle at the middle point) / (a + b)]^2`, with `a = |s0 s1|`, `b = |s1 s2|`.

    Zero for a straight line; repeated points are dropped first.
    """
    p = _distinct(points)
    total = 0.0
    for k in range(1, len(p) - 1):
        a = np.linalg.norm(p[k] - p[k - 1])
        b = np.linalg.norm(p[k + 1] - p[k])
        c = np.linalg.norm(p[k + 1] - p[k - 1])
        # Law of cosines for the angle at the middle point.
        cos = np.clip((a * a + b * b - c * c) / (2 * a * b), -1.0, 1.0)
        angle = np.arccos(cos)
        total += (2.0 * (np.pi - angle) / (a + b)) ** 2
    return float(total)


def angle_over_length(points: np.ndarray) -> float:
    """AOL: the sum of absolute wrapped heading changes divided by the path length (rad/m)."""
    p = _distinct(points)
    length = path_length(p)
    if len(p) < 3 or length == 0:
        return 0.0
    heading = np.arctan2(np.diff(p[:, 1]), np.diff(p[:, 0]))
    change = np.angle(np.exp(1j * np.diff(heading)))
    return float(np.abs(change).sum() / length)


def _distinct(points: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    p = np.asarray(points, dtype=float)
    if len(p) == 0:
        return p
    keep = np.r_[True, np.linalg.norm(np.diff(p, axis=0), axis=1) > tol]
    return p[keep]


def resample(points: np.ndarray, spacing: float) -> np.ndarray:
    """Points every `spacing` metres of arc length along the polyline `(N, 2)`, ends kept.

    Smoothness and AOL depend on how densely a path is sampled (and explode on the near-repeated
    points of a robot standing still), so every path is compared at one spacing.
    """
    p = _distinct(points)
    if len(p) < 2:
        return p
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))]
    count = max(int(np.ceil(s[-1] / spacing)), 1)
    at = np.linspace(0.0, s[-1], count + 1)
    return np.column_stack([np.interp(at, s, p[:, 0]), np.interp(at, s, p[:, 1])])


def path_metrics(points: np.ndarray, spacing: float = 0.1) -> dict[str, float]:
    """`path_length_m` of the points, `smoothness` and `aol` of them resampled at `spacing`."""
    even = resample(points, spacing)
    return {
        "path_length_m": path_length(points),
        "smoothness": smoothness(even),
        "aol": angle_over_length(even),
    }
