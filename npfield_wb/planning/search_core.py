"""The SE(2) search's compiled core (numba): node store, open lists, closed set, expansion,
primitive placement, the pose-table screen, the kept exact distances, the analytic expansion
and the heuristic lookups.

`search` runs the search of `planning.hybrid_astar` to its end (a path, no path, or the
budget) in compiled code. What only Python has it asks for through the current callbacks
(`planning.compiled_callbacks`): Coal's exact distance of a pose that the table and the kept
distances (`planning.certificates`) cannot decide, the fine check of a motion that leaves a
start closer than a motion's margin, the arm motion of a switch between arm modes, and the
clock (every `CLOCK_EVERY` pops). Poses are placed, binned and looked up as
`planning.compiled_geometry` does, the arithmetic of the NumPy search it replaced, so the
two make the same expansions (docs/benchmarks.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from npfield_wb.planning.analytic_expansion import analytic
from npfield_wb.planning.certificates import decide
from npfield_wb.planning.compiled_callbacks import (
    Callbacks,
    _ask_departure,
    _ask_out_of_time,
    _ask_switch,
    using,
)
from npfield_wb.planning.compiled_checks import confirm_motion, screen_motion
from npfield_wb.planning.compiled_geometry import (
    CARRIED,
    FORWARD,
    P_ANALYTIC_RADIUS,
    P_BIN_M,
    P_BIN_RAD,
    P_BUCKET_M,
    P_CHANGE_PENALTY,
    P_CHECK_M,
    P_CHECK_RAD,
    P_CLEARANCE_M,
    P_CLEARANCE_WEIGHT,
    P_GOAL_TOL_M,
    P_GOAL_TOL_RAD,
    P_HEADING_RAD,
    P_LEAST_SWITCH,
    P_RES,
    P_REVERSE_PENALTY,
    P_ROTATION_COST,
    P_SLOTS,
    P_STOWED_FACTOR,
    P_TURN_PENALTY,
    P_WEIGHT,
    Q_A,
    Q_ANALYTIC_EVERY,
    Q_BIN_COLS,
    Q_BIN_ROWS,
    Q_BINS,
    Q_BUCKET_COLS,
    Q_BUCKET_ROWS,
    Q_H,
    Q_SECTORS,
    Q_SLOTS,
    Q_W,
    ROTATE,
    bin_of,
    compose,
    reduced_sum,
    wrap,
)
from npfield_wb.planning.heuristic import cost_to_go_2d
from npfield_wb.planning.open_list import heap_pop, heap_push
from npfield_wb.planning.search_estimates import heuristics, mode_value
from npfield_wb.potential.distance_bounds import warm_up as distance_warm_up

FOUND, FOUND_ANALYTIC, NO_PATH, BUDGET = 0, 1, 2, 3
"""How `search` ended."""
CLOCK_EVERY = 256
"""The clock is read at the first pop and every this many after."""

# Node flags.
PENDING, SWITCH_PENDING, MOVED, DEPARTING = 1, 2, 4, 8
# A node's motion (`prim`): a primitive's index, or one of these.
START, SWITCH, ANALYTIC = -1, -2, -3


# ---------------------------------------------------------------- the search
# `prims`, the motion primitives: (rel (S, 3) their samples one after the other, starts (P,),
# counts (P,), directions (P,), lengths (P,), turns (P,)).
# `tree`, the nodes: (pose (N, 3), parent (N,), prim (N,), mode (N,), arriving (N,),
# cost (N,), flags (N,)), room for N; `queues`: (f, g, node) each `(2, Q)`, and `size (2,)`.
# `fields`, the estimates: (relaxed per mode, reach (modes,), flat per mode).
# `counters` (int64): nodes, expansions, pops, turn, modes in use, max expansions, the
# node a found path ends at; `out` (float64): the found path's cost.
# `prims`, the motion primitives: (rel (S, 3) their samples one after the other, starts (P,),
# counts (P,), directions (P,), lengths (P,), turns (P,)).
# `tree`, the nodes: (pose (N, 3), parent (N,), prim (N,), mode (N,), arriving (N,),
# cost (N,), flags (N,)), room for N; `queues`: (f, g, node) each `(2, Q)`, and `size (2,)`.
# `fields`, the estimates: (relaxed per mode, reach (modes,), flat per mode).
# `counters` (int64): nodes, expansions, pops, turn, modes in use, max expansions, the
# node a found path ends at; `out` (float64): the found path's cost.
C_NODES, C_EXPANSIONS, C_POPS, C_TURN, C_IN_USE, C_MAX, C_END = range(7)

C_SLOTS = 7


@njit(cache=True)
def _grown_tree(tree, need):
    pose, parent, prim, mode, arriving, cost, flags = tree
    cap = len(parent)
    if need <= cap:
        return tree
    new = max(need, 2 * cap)
    p2 = np.empty((new, 3))
    p2[:cap] = pose
    out = (p2,)
    a = np.empty(new, np.int64)
    a[:cap] = parent
    b = np.empty(new, np.int64)
    b[:cap] = prim
    c = np.empty(new, np.int64)
    c[:cap] = mode
    d = np.empty(new, np.int64)
    d[:cap] = arriving
    e = np.empty(new)
    e[:cap] = cost
    f = np.zeros(new, np.int64)
    f[:cap] = flags
    return (out[0], a, b, c, d, e, f)


@njit(cache=True)
def _grown_queues(queues, need):
    hf, hg, hn, size = queues
    cap = hf.shape[1]
    if need <= cap:
        return queues
    new = max(need, 2 * cap)
    f2 = np.empty((2, new))
    g2 = np.empty((2, new))
    n2 = np.empty((2, new), np.int64)
    f2[:, :cap] = hf
    g2[:, :cap] = hg
    n2[:, :cap] = hn
    return (f2, g2, n2, size)


@njit(cache=True)
def _add(tree, counters, parent, pose, prim, mode, arriving, cost, flags):
    pose_a, parent_a, prim_a, mode_a, arriving_a, cost_a, flags_a = tree
    k = counters[C_NODES]
    pose_a[k, 0], pose_a[k, 1], pose_a[k, 2] = pose[0], pose[1], pose[2]
    parent_a[k], prim_a[k], mode_a[k], arriving_a[k] = parent, prim, mode, arriving
    cost_a[k], flags_a[k] = cost, flags
    counters[C_NODES] = k + 1
    return k


@njit(cache=True)
def node_samples(tree, node, prims):
    """`(K, 3)` the poses along the primitive motion that reached `node` (its own pose
    alone for the start and a switch)."""
    pose, parent, prim = tree[0], tree[1], tree[2]
    k = prim[node]
    if k < 0:
        return pose[node : node + 1].copy()
    rel, starts, counts = prims[0], prims[1], prims[2]
    out = np.empty((counts[k], 3))
    compose(pose[parent[node]], rel, starts[k], counts[k], out)
    return out


@njit(cache=True)
def search(goal, prims, tabs, certs, fields, par, ipar, tree, queues, closed, counters, out):
    """Run the search from where its state stands (a new one: the start as node 0, in both
    queues) until a path, no path, or the budget (`C_MAX` expansions, or the clock).

    Returns `(how, tree, queues, shot, shot_directions)`: `FOUND` (the path ends at node
    `counters[C_END]`, cost `out[0]`), `FOUND_ANALYTIC` (then at the shot's samples, after
    that node), `NO_PATH` or `BUDGET` (the popped entry put back, so a search going on from
    here makes the expansions an uninterrupted one would). The tree and queues may have
    been reallocated to grow.
    """
    rel, starts, counts, pdir, plen, pturn = prims
    relaxed, reach, flat = fields
    in_use = counters[C_IN_USE]
    n_prims = len(starts)
    total = rel.shape[0]
    world = np.empty((total, 3))
    wset = np.empty(total, np.bool_)
    short = np.empty(total)
    d1 = np.empty(total)
    refused = np.empty(n_prims, np.bool_)
    factor_stowed = par[P_STOWED_FACTOR]
    cm = par[P_CLEARANCE_M]
    no_shot = (np.empty((0, 3)), np.empty(0, np.int64))
    while queues[3][0] > 0 or queues[3][1] > 0:
        hf, hg, hn, size = queues
        q = counters[C_TURN] % 2
        counters[C_TURN] += 1
        if size[q] == 0:
            continue
        f_pop, g_pop, node = heap_pop(hf, hg, hn, size, q)
        counters[C_POPS] += 1
        if counters[C_POPS] % CLOCK_EVERY == 1:  # the first pop too
            if _ask_out_of_time():
                counters[C_MAX] = min(counters[C_MAX], counters[C_EXPANSIONS])
        pose_a, parent_a, _, mode_a, arriving_a, cost_a, flags_a = tree
        g_node = cost_a[node]
        pose = pose_a[node].copy()
        mode = mode_a[node]
        key = bin_of(pose[0], pose[1], pose[2], mode, par, ipar)
        if closed[key]:
            continue
        parent = parent_a[node]
        if parent >= 0 and flags_a[parent] & DEPARTING and not flags_a[node] & SWITCH_PENDING:
            samples = node_samples(tree, node, prims)
            parent_pose = pose_a[parent].copy()
            answer = _ask_departure(parent_pose, samples, pose, mode)
            if answer == 0:
                continue
            if answer == 2:
                flags_a[node] |= DEPARTING
        elif flags_a[node] & PENDING:
            samples = node_samples(tree, node, prims)
            if not confirm_motion(samples, len(samples), mode, tabs, certs, par, ipar):
                continue
        if flags_a[node] & SWITCH_PENDING:
            flags_a[node] &= ~SWITCH_PENDING
            parents = parent_a[: counters[C_NODES]]
            ok, extra = _ask_switch(node, pose, mode, parents)
            if not ok:
                continue
            flags_a[node] |= MOVED
            if extra > 1e-9:
                # The arm motion takes longer than the straight one it was queued with.
                cost_a[node] = g_node + extra
                queues = _grown_queues(queues, max(size[0], size[1]) + 1)
                h0, h1 = heuristics(
                    pose[0], pose[1], pose[2], mode, goal, relaxed, reach, flat, in_use, par, ipar
                )
                hf, hg, hn, size = queues
                g_new = g_node + extra
                heap_push(hf, hg, hn, size, 0, g_new + h0, g_new, node)
                heap_push(hf, hg, hn, size, 1, g_new + h1, g_new, node)
                continue
        if counters[C_EXPANSIONS] >= counters[C_MAX]:
            heap_push(hf, hg, hn, size, q, f_pop, g_pop, node)
            counters[C_TURN] -= 1
            return BUDGET, tree, queues, no_shot[0], no_shot[1]
        closed[key] = 1
        counters[C_EXPANSIONS] += 1
        expansions = counters[C_EXPANSIONS]
        near = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        if mode == CARRIED:
            if near <= par[P_GOAL_TOL_M] and abs(wrap(goal[2] - pose[2])) <= par[P_GOAL_TOL_RAD]:
                counters[C_END] = node
                out[0] = g_node
                return FOUND, tree, queues, no_shot[0], no_shot[1]
            if expansions % ipar[Q_ANALYTIC_EVERY] == 0 or near <= par[P_ANALYTIC_RADIUS]:
                shot, shot_dirs, shot_cost = analytic(pose, goal, tabs, certs, par, ipar)
                if len(shot_dirs):
                    counters[C_END] = node
                    out[0] = g_node + shot_cost
                    return FOUND_ANALYTIC, tree, queues, shot, shot_dirs
        # Expand: every primitive placed and screened at once.
        tree = _grown_tree(tree, counters[C_NODES] + n_prims + in_use)
        queues = _grown_queues(queues, max(queues[3][0], queues[3][1]) + n_prims + in_use)
        hf, hg, hn, size = queues
        pose_a, parent_a, _, mode_a, arriving_a, cost_a, flags_a = tree
        compose(pose, rel, 0, total, world)
        arriving = arriving_a[node]
        factor_mode = 1.0 if mode == CARRIED else factor_stowed
        for k in range(n_prims):
            lo, n = starts[k], counts[k]
            end = world[lo + n - 1]
            if closed[bin_of(end[0], end[1], end[2], mode, par, ipar)]:
                refused[k] = True  # reached already: no need to screen it
                continue
            refused[k] = screen_motion(
                world[lo : lo + n], n, mode, tabs, par, ipar, d1, wset[lo : lo + n]
            )
            for i in range(n):
                short[lo + i] = min(max(cm - d1[i], 0.0), cm)
        for k in range(n_prims):
            if refused[k]:
                continue
            lo, n = starts[k], counts[k]
            end = world[lo + n - 1]
            direction = pdir[k]
            if direction == ROTATE:
                step = par[P_ROTATION_COST] * abs(pturn[k])
            else:
                factor = 1.0 if direction == FORWARD else par[P_REVERSE_PENALTY]
                step = plen[k] * factor + par[P_TURN_PENALTY] * abs(pturn[k])
                if arriving != ROTATE and arriving != direction:
                    step += par[P_CHANGE_PENALTY]
            mean = reduced_sum(short, lo, n) / n
            step += par[P_CLEARANCE_WEIGHT] * mean * max(plen[k], 0.05)
            h0, h1 = heuristics(
                end[0], end[1], end[2], mode, goal, relaxed, reach, flat, in_use, par, ipar
            )
            if h0 == np.inf or h1 == np.inf:
                continue  # a relaxation has no path from there
            cost = g_node + step * factor_mode
            heading = direction if direction != ROTATE else arriving
            pending = False
            for i in range(n):
                if not wset[lo + i]:
                    pending = True
                    break
            child = _add(
                tree, counters, node, end, k, mode, heading, cost, PENDING if pending else 0
            )
            heap_push(hf, hg, hn, size, 0, cost + h0, cost, child)
            heap_push(hf, hg, hn, size, 1, cost + h1, cost, child)
        if flags_a[node] & MOVED or in_use == 1:
            continue  # the arm has just moved here, or the search keeps the carried pose
        # Switch only where the relaxed estimate says it pays: stow where the stowed way on,
        # with both switches, looks cheaper than the carried one; take the carried pose
        # back wherever it has a way on.
        weight, least = par[P_WEIGHT], par[P_LEAST_SWITCH]
        carried = mode_value(
            pose[0], pose[1], pose[2], goal, 0, relaxed[CARRIED], reach[CARRIED], par, ipar
        )
        for other in range(in_use):
            if other == mode or closed[bin_of(pose[0], pose[1], pose[2], other, par, ipar)]:
                continue
            value = mode_value(
                pose[0], pose[1], pose[2], goal, 0, relaxed[other], reach[other], par, ipar
            )
            if other != CARRIED and not (weight * value + 2 * least < weight * carried):
                continue
            if other == CARRIED and not math.isfinite(carried):
                continue
            h0, h1 = heuristics(
                pose[0], pose[1], pose[2], other, goal, relaxed, reach, flat, in_use, par, ipar
            )
            if h0 == np.inf or h1 == np.inf:
                continue
            cost = g_node + least
            child = _add(tree, counters, node, pose, SWITCH, other, arriving, cost, SWITCH_PENDING)
            heap_push(hf, hg, hn, size, 0, cost + h0, cost, child)
            heap_push(hf, hg, hn, size, 1, cost + h1, cost, child)
    return NO_PATH, tree, queues, no_shot[0], no_shot[1]


_WARM = []


def warm_up() -> None:
    """Compile (or load from numba's cache) the search on a problem of one cell, once per
    process, so that a planning budget does not pay for it. The types are those
    `HybridAStar` hands over."""
    if _WARM:
        return
    cells = 72 * 3 * 3
    par = np.zeros(P_SLOTS)
    par[[P_RES, P_BIN_M, P_BIN_RAD, P_HEADING_RAD, P_BUCKET_M]] = 1.0
    par[[P_CHECK_M, P_CHECK_RAD, P_GOAL_TOL_M, P_GOAL_TOL_RAD]] = 1.0
    par[P_WEIGHT] = 1.0
    ipar = np.ones(Q_SLOTS, np.int64)
    ipar[[Q_A, Q_BINS]] = 72
    ipar[[Q_H, Q_W, Q_BIN_ROWS, Q_BIN_COLS, Q_BUCKET_ROWS, Q_BUCKET_COLS]] = 3
    ipar[Q_SECTORS] = 16
    one = np.ones(1)
    prims = (np.zeros((1, 3)), np.zeros(1, np.int64), np.ones(1, np.int64)) + (
        np.zeros(1, np.int64),
        np.zeros(1),
        np.zeros(1),
    )
    tabs = (
        np.ones((1, cells)),
        np.zeros((1, cells), np.bool_),
        one * 0.1,
        one * 0.1,
        one * 0.1,
        one,
        np.zeros(1, np.int64),
        np.ones(1, np.int64),
    )
    certs = (
        np.full((1, 3 * 3 * 16), -1, np.int64),
        np.zeros((1, 8), np.int64),
        np.zeros((1, 8, 4)),
        np.zeros(1, np.int64),
        np.zeros((1, 3 * 3 * 16, 2)),
    )
    field = np.zeros((1, cells))
    field.flags.writeable = False
    flat = np.zeros((1, 9))
    flat.flags.writeable = False
    fields = (field, np.full(1, np.inf), flat)
    tree = (np.zeros((4, 3)),) + tuple(np.zeros(4, np.int64) for _ in range(4))
    tree = (*tree, np.zeros(4), np.zeros(4, np.int64))
    tree[1][0] = -1
    queues = (np.zeros((2, 4)), np.zeros((2, 4)), np.zeros((2, 4), np.int64), np.ones(2, np.int64))
    counters = np.zeros(C_SLOTS, np.int64)
    counters[[C_NODES, C_IN_USE, C_MAX]] = 1
    goal = np.zeros(3)
    with using(Callbacks()):
        search(
            goal,
            prims,
            tabs,
            certs,
            fields,
            par,
            ipar,
            tree,
            queues,
            np.zeros(2 * 72 * 9, np.uint8),
            counters,
            np.zeros(1),
        )
        decide(np.zeros((1, 3)), 0, 0, 0.1, True, 1.0, certs, par, ipar, np.zeros(1, np.bool_))
    cost_to_go_2d(np.ones((2, 2), bool), 0, 1.0)  # the estimates' Dijkstra
    distance_warm_up()  # and the exact distance's bounds
    _WARM.append(True)
