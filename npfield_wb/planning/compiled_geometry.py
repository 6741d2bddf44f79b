"""Poses as the SE(2) search's compiled code places, wraps, bins and looks them up: the
arithmetic of the NumPy search it replaced, operation for operation (the same placement,
rounding, wrapping and pairwise sums), so that both make the same expansions; and the slots
of the settings array the compiled code reads (`par`, float64, and `ipar`, int64).
"""

from __future__ import annotations

import hashlib
import math
from pathlib import Path

import numpy as np
from numba import njit

COMPILED_MODULES = (
    "compiled_geometry",
    "compiled_callbacks",
    "certificates",
    "open_list",
    "compiled_checks",
    "analytic_expansion",
    "search_estimates",
    "search_core",
)
"""The planning modules whose compiled functions call each other across modules."""


def _drop_stale_compiled_code() -> None:
    """Remove numba's cached code of `COMPILED_MODULES` when any of their sources changed.

    numba keys a function's cache by its own file alone, so a function compiled with a
    callee from another module would keep the callee's old code after that module changed.
    The sources' digest is kept beside the cache; a cache numba keeps elsewhere (an install
    whose folder is not writable) belongs to files that change only by reinstalling, which
    numba notices."""
    here = Path(__file__).parent
    digest = hashlib.sha1()
    for name in COMPILED_MODULES:
        digest.update((here / f"{name}.py").read_bytes())
    cache = here / "__pycache__"
    stamp = cache / "compiled_sources.sha1"
    try:
        if stamp.exists() and stamp.read_text() == digest.hexdigest():
            return
        for name in COMPILED_MODULES:
            for old in [*cache.glob(f"{name}.*.nbi"), *cache.glob(f"{name}.*.nbc")]:
                old.unlink(missing_ok=True)
        cache.mkdir(exist_ok=True)
        stamp.write_text(digest.hexdigest())
    except OSError:
        pass  # a folder that cannot be written holds no cache of numba's either


_drop_stale_compiled_code()

FORWARD, REVERSE, ROTATE = 1, -1, 0
CARRIED = 0

# Settings slots (float64 array `par`).
# Parameter slots (float64 array `par`).
(
    P_X0,
    P_Y0,
    P_RES,
    P_BIN_M,
    P_BIN_RAD,
    P_HEADING_RAD,
    P_CLEARANCE_M,
    P_CLEARANCE_WEIGHT,
    P_ROTATION_COST,
    P_REVERSE_PENALTY,
    P_TURN_PENALTY,
    P_CHANGE_PENALTY,
    P_GOAL_TOL_M,
    P_GOAL_TOL_RAD,
    P_ANALYTIC_RADIUS,
    P_WEIGHT,
    P_LEAST_SWITCH,
    P_STOWED_FACTOR,
    P_CHECK_M,
    P_CHECK_RAD,
    P_BUCKET_M,
) = range(21)

P_SLOTS = 21
# Settings slots (int64 array `ipar`).
# Integer parameter slots (int64 array `ipar`).
(
    Q_A,
    Q_H,
    Q_W,
    Q_BINS,
    Q_BIN_ROWS,
    Q_BIN_COLS,
    Q_GROUPS,
    Q_ANALYTIC_EVERY,
    Q_REVERSE,
    Q_SECTORS,
    Q_BUCKET_ROWS,
    Q_BUCKET_COLS,
) = range(12)

Q_SLOTS = 12


@njit(cache=True)
def wrap(a):
    """`se2.wrap_angle` of one angle, bit for bit: a remainder of a number already in
    `[0, 2 pi)` is that number, so only the others pay for it."""
    t = a + math.pi
    if not (0.0 <= t < 2.0 * math.pi):
        t = t % (2.0 * math.pi)
    return t - math.pi


@njit(cache=True)
def _pairwise(a, lo, n):
    """NumPy's pairwise sum of `a[lo:lo + n]`, as its reductions add."""
    if n < 8:
        res = 0.0
        for i in range(n):
            res += a[lo + i]
        return res
    if n <= 128:
        r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
        r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
        i = 8
        while i < n - (n % 8):
            r0 += a[lo + i]
            r1 += a[lo + i + 1]
            r2 += a[lo + i + 2]
            r3 += a[lo + i + 3]
            r4 += a[lo + i + 4]
            r5 += a[lo + i + 5]
            r6 += a[lo + i + 6]
            r7 += a[lo + i + 7]
            i += 8
        res = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
        while i < n:
            res += a[lo + i]
            i += 1
        return res
    n2 = n // 2
    n2 -= n2 % 8
    return _pairwise(a, lo, n2) + _pairwise(a, lo + n2, n - n2)


@njit(cache=True)
def reduced_sum(a, lo, n):
    """`np.add.reduce(a[lo:lo + n])` with NumPy's order of additions."""
    if n == 0:
        return 0.0
    return a[lo] + _pairwise(a, lo + 1, n - 1)


@njit(cache=True)
def compose(pose, rel, lo, n, out):
    """`out[:n]`: the world poses of `rel[lo:lo + n]` taken from `pose (3,)`."""
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    for i in range(n):
        rx, ry = rel[lo + i, 0], rel[lo + i, 1]
        out[i, 0] = (c * rx + (-s) * ry) + pose[0]
        out[i, 1] = (s * rx + c * ry) + pose[1]
        out[i, 2] = wrap(pose[2] + rel[lo + i, 2])


@njit(cache=True)
def table_index(x, y, theta, par, ipar):
    """The flat index of a pose's nearest cell centre and heading in an `(A, H, W)` table;
    -1 off the map."""
    a, h, w = ipar[Q_A], ipar[Q_H], ipar[Q_W]
    col = np.rint((x - par[P_X0]) / par[P_RES])
    row = np.rint((y - par[P_Y0]) / par[P_RES])
    k = int(np.rint((wrap(theta) + math.pi) / (2 * math.pi / a))) % a
    if not (0 <= col < w and 0 <= row < h):
        return -1
    return (k * h + int(row)) * w + int(col)


@njit(cache=True)
def bin_of(x, y, theta, mode, par, ipar):
    """The closed set's index of a pose's search bin (cell, heading bin) in `mode`."""
    k = int(np.rint((wrap(theta) + math.pi) / par[P_BIN_RAD]))
    row = math.floor((y - par[P_Y0] + par[P_RES] / 2) / par[P_BIN_M])
    col = math.floor((x - par[P_X0] + par[P_RES] / 2) / par[P_BIN_M])
    rows, cols, bins = ipar[Q_BIN_ROWS], ipar[Q_BIN_COLS], ipar[Q_BINS]
    row = min(max(row, 0), rows - 1)
    col = min(max(col, 0), cols - 1)
    return ((mode * rows + row) * cols + col) * bins + k % bins


@njit(cache=True)
def arc_samples(length, turn, step_m, step_rad, out, lo):
    """`arc_samples` of `planning.motion_primitives` into `out[lo:]`; returns the count."""
    count = max(1, math.ceil(abs(length) / step_m), math.ceil(abs(turn) / step_rad))
    step = 1.0 / count
    for i in range(count):
        s = 1.0 if i == count - 1 else (i + 1) * step
        theta = turn * s
        if abs(turn) < 1e-12:
            out[lo + i, 0], out[lo + i, 1] = length * s, 0.0
        else:
            radius = length / turn
            out[lo + i, 0] = radius * math.sin(theta)
            out[lo + i, 1] = radius * (1.0 - math.cos(theta))
        out[lo + i, 2] = theta
    return count
