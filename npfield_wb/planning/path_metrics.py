"""Path metrics as Bench-MR defines them."""

from __future__ import annotations

import itertools

import numpy as np

from npfield_wb.se2 import wrap_angle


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
    change = wrap_angle(np.diff(heading))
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


def cusps(poses: np.ndarray, least_m: float = 0.02) -> int:
    """Changes between forward and reverse travel along `(N, 3)` poses (metres, radians),
    counting only runs of one sense that drive at least `least_m` (so that a controller's
    millimetre creep is not a cusp)."""
    poses = np.asarray(poses, dtype=float)
    if len(poses) < 2:
        return 0
    step = np.diff(poses[:, :2], axis=0)
    along = step[:, 0] * np.cos(poses[:-1, 2]) + step[:, 1] * np.sin(poses[:-1, 2])
    senses, lengths = [], []
    for value in along[np.abs(along) > 1e-6]:
        sense = 1 if value > 0 else -1
        if senses and senses[-1] == sense:
            lengths[-1] += abs(value)
        else:
            senses.append(sense)
            lengths.append(abs(value))
    kept = [s for s, length in zip(senses, lengths, strict=True) if length >= least_m]
    return int(sum(a != b for a, b in itertools.pairwise(kept)))


def turns_in_place(poses: np.ndarray, within_m: float = 0.03, least_rad: float = 0.3) -> int:
    """Rotations on the spot along `(N, 3)` poses: stretches that stay within `within_m` of
    where they began while the heading turns by at least `least_rad` in all."""
    poses = np.asarray(poses, dtype=float)
    count, first, turned = 0, 0, 0.0
    for k in range(1, len(poses)):
        if np.hypot(*(poses[k, :2] - poses[first, :2])) > within_m:
            count += turned >= least_rad
            first, turned = k, 0.0
        else:
            turned += abs(wrap_angle(float(poses[k, 2] - poses[k - 1, 2])))
    return int(count + (turned >= least_rad))


def path_metrics(points: np.ndarray, spacing: float = 0.1) -> dict[str, float]:
    """`path_length_m` of the points `(N, 2)` (or poses `(N, 3)`), `smoothness` and `aol` of
    them resampled at `spacing`; for poses also their `cusps` and `turns_in_place`."""
    points = np.asarray(points, dtype=float)
    even = resample(points[:, :2], spacing)
    out = {
        "path_length_m": path_length(points[:, :2]),
        "smoothness": smoothness(even),
        "aol": angle_over_length(even),
    }
    if points.shape[1] == 3:
        out["cusps"] = cusps(points)
        out["turns_in_place"] = turns_in_place(points)
    return out
