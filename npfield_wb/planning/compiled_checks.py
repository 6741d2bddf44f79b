"""The SE(2) search's pose check, compiled: the pose tables' screen of a motion and the
confirmation of what they leave open, by the kept exact distances or Coal
(`planning.certificates`). A pose is accepted only where a table's bound or an exact
distance says it keeps the margin (`planning.se2_collision` proves the bounds)."""

from __future__ import annotations

import numpy as np
from numba import njit

from npfield_wb.planning.certificates import decide
from npfield_wb.planning.compiled_geometry import (
    table_index,
)

# `tabs`, the checkers' tables: (dists, insides, upper, lower, margin, radius, first, count):
# per member (one checker; a mode whose arm may take several configurations has several, a
# pose clear where it is clear for each) its flat `(A * H * W)` tabulated distance and
# obstacle-inside table, its bounds (`upper_m`, `lower_m`), a motion's margin and its radius;
# per mode the first member and the count. `certs`, per member its kept exact distances:
# (heads, nexts, datas, counts, spans), each count a one-element array of the store's own
# and each span the least and greatest distance kept per bucket.


@njit(cache=True)
def screen_motion(poses, n, mode, tabs, par, ipar, d_out, settled):
    """The table's verdict on a motion `poses[:n]` in `mode`: whether it is refused; per pose
    the least tabulated distance into `d_out` and whether every member's table accepts it
    into `settled` (both left unfinished for a refused motion, which needs neither)."""
    dists, insides, upper, lower, margin, _, first, count = tabs
    for i in range(n):
        settled[i] = True
        d_out[i] = np.inf
    for m in range(first[mode], first[mode] + count[mode]):
        distance, inside = dists[m], insides[m]
        for i in range(n):
            at = table_index(poses[i, 0], poses[i, 1], poses[i, 2], par, ipar)
            d = -np.inf if at < 0 else distance[at]
            if at < 0 or inside[at] or d + upper[m] < margin[m]:
                return True
            if not d - lower[m] >= margin[m]:
                settled[i] = False
            if d < d_out[i]:
                d_out[i] = d
    return False


@njit(cache=True)
def confirm_motion(poses, n, mode, tabs, certs, par, ipar):
    """Whether a motion `poses[:n]` the table does not refuse keeps each member's margin at
    every pose: for each member, the poses its table does not settle, closest by the table
    first (where one is not clear it is most often that one)."""
    dists, _, _, lower, margin, radius, first, count = tabs
    d = np.empty(n)
    idx = np.empty(n, np.int64)
    for m in range(first[mode], first[mode] + count[mode]):
        distance = dists[m]
        k = 0
        for i in range(n):
            at = table_index(poses[i, 0], poses[i, 1], poses[i, 2], par, ipar)
            di = -np.inf if at < 0 else distance[at]
            if not di - lower[m] >= margin[m]:
                d[k] = di
                idx[k] = i
                k += 1
        if k == 0:
            continue
        order = np.argsort(d[:k], kind="mergesort")
        job = np.empty((k, 3))
        for j in range(k):
            row = idx[order[j]]
            job[j, 0], job[j, 1], job[j, 2] = poses[row, 0], poses[row, 1], poses[row, 2]
        ok = np.empty(k, np.bool_)
        if not decide(job, k, m, margin[m], True, radius[m], certs, par, ipar, ok):
            return False
    return True
