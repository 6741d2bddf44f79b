"""The SE(2) search's analytic expansion, compiled: rotate, drive straight (forward or in
reverse), rotate to the goal heading; tried as the search goes, it reaches the goal pose
exactly where its motion is clear."""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from npfield_wb.planning.compiled_checks import confirm_motion, screen_motion
from npfield_wb.planning.compiled_geometry import (
    CARRIED,
    FORWARD,
    P_CHECK_M,
    P_CHECK_RAD,
    P_CLEARANCE_M,
    P_CLEARANCE_WEIGHT,
    P_REVERSE_PENALTY,
    P_ROTATION_COST,
    Q_REVERSE,
    REVERSE,
    ROTATE,
    arc_samples,
    compose,
    reduced_sum,
    wrap,
)


@njit(cache=True)
def analytic(pose, goal, tabs, certs, par, ipar):
    """Rotate, drive straight (forward or in reverse), rotate to the goal, carried: the best
    clear one's `(samples (K, 3), directions (K,), cost)`; K = 0 where none is clear."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    dist = math.hypot(dx, dy)
    best_s = np.empty((0, 3))
    best_d = np.empty(0, np.int64)
    best_cost = np.inf
    step_m, step_rad = par[P_CHECK_M], par[P_CHECK_RAD]
    tmp = np.empty((0, 3))
    for direction in (FORWARD, REVERSE):
        if direction == REVERSE and ipar[Q_REVERSE] == 0:
            continue
        if dist < 1e-9:
            facing = pose[2]
        else:
            facing = math.atan2(dy, dx) + (0.0 if direction == FORWARD else math.pi)
        turn1 = wrap(facing - pose[2])
        turn2 = wrap(goal[2] - facing)
        lengths = (0.0, direction * dist, 0.0)
        turns = (turn1, 0.0, turn2)
        kinds = (ROTATE, direction, ROTATE)
        total = 0
        for j in range(3):
            if abs(lengths[j]) < 1e-9 and abs(turns[j]) < 1e-9:
                continue
            total += max(
                1, math.ceil(abs(lengths[j]) / step_m), math.ceil(abs(turns[j]) / step_rad)
            )
        if total == 0:
            continue
        samples = np.empty((total, 3))
        dirs = np.empty(total, np.int64)
        if len(tmp) < total:
            tmp = np.empty((total, 3))
        start = pose.copy()
        at = 0
        for j in range(3):
            if abs(lengths[j]) < 1e-9 and abs(turns[j]) < 1e-9:
                continue
            cnt = arc_samples(lengths[j], turns[j], step_m, step_rad, tmp, 0)
            compose(start, tmp, 0, cnt, samples[at:])
            dirs[at : at + cnt] = kinds[j]
            at += cnt
            start = samples[at - 1].copy()
        d = np.empty(total)
        settled = np.empty(total, np.bool_)
        if screen_motion(samples, total, CARRIED, tabs, par, ipar, d, settled):
            continue  # not clear, whatever it costs
        cm = par[P_CLEARANCE_M]
        short = np.empty(total)
        for i in range(total):
            short[i] = min(max(cm - d[i], 0.0), cm)
        mean = reduced_sum(short, 0, total) / total
        length_cost = dist * (1.0 if direction == FORWARD else par[P_REVERSE_PENALTY])
        cost = (length_cost + par[P_ROTATION_COST] * (abs(turn1) + abs(turn2))) + (
            par[P_CLEARANCE_WEIGHT] * mean * max(dist, 0.05)
        )
        if len(best_d) and cost >= best_cost:
            continue
        if confirm_motion(samples, total, CARRIED, tabs, certs, par, ipar):
            best_s, best_d, best_cost = samples, dirs, cost
    return best_s, best_d, best_cost
