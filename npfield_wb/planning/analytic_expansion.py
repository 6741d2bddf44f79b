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
def arc_end(length, turn, out):
    """`out[0]`: the last pose of `arc_samples(length, turn, ...)`, with its arithmetic."""
    theta = turn * 1.0
    if abs(turn) < 1e-12:
        out[0, 0], out[0, 1] = length * 1.0, 0.0
    else:
        radius = length / turn
        out[0, 0] = radius * math.sin(theta)
        out[0, 1] = radius * (1.0 - math.cos(theta))
    out[0, 2] = theta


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
        counts = np.zeros(3, np.int64)
        for j in range(3):
            if abs(lengths[j]) < 1e-9 and abs(turns[j]) < 1e-9:
                continue
            counts[j] = max(
                1, math.ceil(abs(lengths[j]) / step_m), math.ceil(abs(turns[j]) / step_rad)
            )
        total = counts.sum()
        if total == 0:
            continue
        samples = np.empty((total, 3))
        dirs = np.empty(total, np.int64)
        d = np.empty(total)
        settled = np.empty(total, np.bool_)
        if len(tmp) < total + 1:
            tmp = np.empty((total + 1, 3))
        # The straight part first, where most shots are refused: it starts where the first
        # turn ends, placed as its last sample is.
        start = pose.copy()
        if counts[0]:
            arc_end(lengths[0], turns[0], tmp)
            compose(pose, tmp, 0, 1, tmp[1:2])
            start = tmp[1].copy()
        refused = False
        at = (0, counts[0], counts[0] + counts[1])
        for j in (1, 0, 2):
            if counts[j] == 0:
                continue
            if j == 0:
                start = pose.copy()
            elif j == 2 and at[2] > 0:
                start = samples[at[2] - 1].copy()  # where the parts before it end
            cnt = arc_samples(lengths[j], turns[j], step_m, step_rad, tmp, 0)
            part = samples[at[j] : at[j] + cnt]
            compose(start, tmp, 0, cnt, part)
            dirs[at[j] : at[j] + cnt] = kinds[j]
            if screen_motion(
                part, cnt, CARRIED, tabs, par, ipar, d[at[j] : at[j] + cnt], settled[at[j] :]
            ):
                refused = True
                break
        if refused:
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
