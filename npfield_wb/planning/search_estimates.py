"""The SE(2) search's estimates of a pose, compiled: per queue the least over the arm modes
in use of the relaxed problem's or the 2D field's cost-to-go (`planning.heuristic`), at least
the straight-line estimate, weighted, plus the arm switches still needed to end carried."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from npfield_wb.planning.compiled_geometry import (
    CARRIED,
    P_GOAL_TOL_M,
    P_GOAL_TOL_RAD,
    P_HEADING_RAD,
    P_LEAST_SWITCH,
    P_RES,
    P_ROTATION_COST,
    P_WEIGHT,
    P_X0,
    P_Y0,
    Q_A,
    Q_GROUPS,
    Q_H,
    Q_W,
    wrap,
)


@njit(cache=True)
def _euclid(x, y, theta, goal, par):
    dist = math.hypot(goal[0] - x, goal[1] - y)
    if dist < par[P_GOAL_TOL_M]:
        turn = abs(wrap(goal[2] - theta))
        return par[P_ROTATION_COST] * max(0.0, turn - par[P_GOAL_TOL_RAD])
    return dist


@njit(cache=True)
def mode_value(x, y, theta, goal, which, values, reach, par, ipar):
    """The unweighted estimate of a pose from one field (`which` 0: the relaxed problem's
    (heading group, cell) nodes, 1: the 2D cells): the field's value, its reach beyond it,
    at least the straight-line estimate."""
    euclid = _euclid(x, y, theta, goal, par)
    a, h, w = ipar[Q_A], ipar[Q_H], ipar[Q_W]
    row = np.rint((y - par[P_Y0]) / par[P_RES])
    col = np.rint((x - par[P_X0]) / par[P_RES])
    value = np.inf
    if 0 <= row < h and 0 <= col < w:
        if which == 0:
            k = int(np.rint((wrap(theta) + math.pi) / par[P_HEADING_RAD]))
            group = (k % a) * ipar[Q_GROUPS] // a
            value = values[(group * h + int(row)) * w + int(col)]
        else:
            value = values[int(row) * w + int(col)]
    return max(reach if value == np.inf else value, euclid)


@njit(cache=True)
def _switches(mode, other, in_use, least):
    if in_use == 1:
        return 0.0
    if mode == CARRIED:
        count = 0 if other == CARRIED else 2
    else:
        count = 1 if (other == CARRIED or other == mode) else 2
    return count * least


@njit(cache=True)
def heuristics(x, y, theta, mode, goal, relaxed, reach, flat, in_use, par, ipar):
    """The weighted estimates of a pose in `mode` for both queues: the least over the modes
    in use of the relaxed problem's (queue 0) or the 2D field's (queue 1) value, at least
    the straight-line estimate, plus the switches needed to end carried."""
    euclid = _euclid(x, y, theta, goal, par)
    a, h, w = ipar[Q_A], ipar[Q_H], ipar[Q_W]
    row = np.rint((y - par[P_Y0]) / par[P_RES])
    col = np.rint((x - par[P_X0]) / par[P_RES])
    on = 0 <= row < h and 0 <= col < w
    node = cell = 0
    if on:
        k = int(np.rint((wrap(theta) + math.pi) / par[P_HEADING_RAD]))
        group = (k % a) * ipar[Q_GROUPS] // a
        cell = int(row) * w + int(col)
        node = group * h * w + cell
    best0 = best1 = np.inf
    for other in range(in_use):
        switches = _switches(mode, other, in_use, par[P_LEAST_SWITCH])
        v = relaxed[other][node] if on else np.inf
        v = max(reach[other] if v == np.inf else v, euclid)
        best0 = min(best0, par[P_WEIGHT] * v + switches)
        v = flat[other][cell] if on else np.inf
        v = max(np.inf if v == np.inf else v, euclid)
        best1 = min(best1, par[P_WEIGHT] * v + switches)
    return best0, best1
