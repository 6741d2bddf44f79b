"""The SE(2) search's compiled core (numba): node store, open lists, closed set, expansion,
primitive placement, the pose-table screen, the kept exact distances, the analytic expansion
and the heuristic lookups.

`search` runs the search of `planning.hybrid_astar` to its end (a path, no path, or the
budget) in compiled code. What only Python has it asks for through the current `Callbacks`
(an object-mode call, about a microsecond): Coal's exact distance of a pose the table and the
kept distances cannot decide, the fine check of a motion that leaves a start closer than a
motion's margin, the arm motion of a switch between arm modes, and the clock (every
`CLOCK_EVERY` pops).

The arithmetic is that of the NumPy search it replaced, operation for operation (the same
placement, rounding, wrapping and pairwise sums), so the two make the same expansions
(docs/benchmarks.md).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, objmode

from npfield_wb.planning.heuristic import cost_to_go_2d
from npfield_wb.potential.whole_body_distance import warm_up as distance_warm_up

FOUND, FOUND_ANALYTIC, NO_PATH, BUDGET = 0, 1, 2, 3
"""How `search` ended."""
CLOCK_EVERY = 256
"""The clock is read at the first pop and every this many after."""
"""The clock is read at the first pop and every this many after."""

# Node flags.
PENDING, SWITCH_PENDING, MOVED, DEPARTING = 1, 2, 4, 8
# A node's motion (`prim`): a primitive's index, or one of these.
START, SWITCH, ANALYTIC = -1, -2, -3

FORWARD, REVERSE, ROTATE = 1, -1, 0
CARRIED = 0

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
    P_DEPARTURE_M,
) = range(22)
P_SLOTS = 22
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
def lookup(poses, n, distance, inside, par, ipar, d_out, bad_out, upper, margin):
    """Per pose of `poses[:n]`: its tabulated distance (`-inf` off the map) into `d_out`, and
    whether the table refuses it into `bad_out`."""
    for i in range(n):
        at = table_index(poses[i, 0], poses[i, 1], poses[i, 2], par, ipar)
        if at < 0:
            d_out[i] = -np.inf
            bad_out[i] = True
        else:
            d = distance[at]
            d_out[i] = d
            bad_out[i] = inside[at] or (d + upper < margin)


# ---------------------------------------------------------------- certificates
@njit(cache=True)
def _bucket(x, y, theta, par, ipar):
    """The certificate bucket of a pose (position and heading sector), -1 outside."""
    b = par[P_BUCKET_M]
    sectors = ipar[Q_SECTORS]
    sector = math.floor((theta + math.pi) / (2 * math.pi) * sectors) % sectors
    bx = math.floor(x / b) - math.floor(par[P_X0] / b) + 1
    by = math.floor(y / b) - math.floor(par[P_Y0] / b) + 1
    if not (0 <= bx < ipar[Q_BUCKET_COLS] and 0 <= by < ipar[Q_BUCKET_ROWS]):
        return -1
    return (by * ipar[Q_BUCKET_COLS] + bx) * sectors + sector


@njit(cache=True)
def _one_verdict(x, y, theta, px, py, pt, d, radius, margin):
    """What one exact distance `d` at `(px, py, pt)` says of a pose: 1 clear, 0 not, -1
    undecided (the distance is 1-Lipschitz in position and `radius`-Lipschitz in heading)."""
    e = math.hypot(x - px, y - py) + radius * abs((theta - pt + math.pi) % (2 * math.pi) - math.pi)
    if d - e >= margin:
        return 1
    if d + e < margin:
        return 0
    return -1


@njit(cache=True)
def certificate_verdict(x, y, theta, radius, margin, head, nxt, data, par, ipar):
    """What the kept exact distances say of a pose: 1 clear, 0 not, -1 undecided. Its own
    bucket first, then the 26 around it."""
    own = _bucket(x, y, theta, par, ipar)
    if own < 0:
        return -1
    sectors = ipar[Q_SECTORS]
    cols = ipar[Q_BUCKET_COLS]
    k = head[own]
    while k >= 0:
        v = _one_verdict(
            x, y, theta, data[k, 0], data[k, 1], data[k, 2], data[k, 3], radius, margin
        )
        if v >= 0:
            return v
        k = nxt[k]
    cell, sector = own // sectors, own % sectors
    by, bx = cell // cols, cell % cols
    for dx in (-1, 0, 1):
        for dy in (-1, 0, 1):
            for ds in (-1, 0, 1):
                if dx == 0 and dy == 0 and ds == 0:
                    continue
                cx, cy = bx + dx, by + dy
                if not (0 <= cx < cols and 0 <= cy < ipar[Q_BUCKET_ROWS]):
                    continue
                k = head[(cy * cols + cx) * sectors + (sector + ds) % sectors]
                while k >= 0:
                    v = _one_verdict(
                        x, y, theta, data[k, 0], data[k, 1], data[k, 2], data[k, 3], radius, margin
                    )
                    if v >= 0:
                        return v
                    k = nxt[k]
    return -1


@njit(cache=True)
def add_certificate(x, y, theta, d, head, nxt, data, count, par, ipar):
    """Keep an exact distance (room for it must be there: `count < len(data)`). Returns the
    new count."""
    data[count, 0], data[count, 1], data[count, 2], data[count, 3] = x, y, theta, d
    at = _bucket(x, y, theta, par, ipar)
    if at >= 0:
        nxt[count] = head[at]
        head[at] = count
    else:
        nxt[count] = -1
    return count + 1


# ---------------------------------------------------------------- open lists
@njit(cache=True)
def _less(hf, hg, hn, q, i, j):
    if hf[q, i] != hf[q, j]:
        return hf[q, i] < hf[q, j]
    if hg[q, i] != hg[q, j]:
        return hg[q, i] < hg[q, j]
    return hn[q, i] < hn[q, j]


@njit(cache=True)
def _swap(hf, hg, hn, q, i, j):
    hf[q, i], hf[q, j] = hf[q, j], hf[q, i]
    hg[q, i], hg[q, j] = hg[q, j], hg[q, i]
    hn[q, i], hn[q, j] = hn[q, j], hn[q, i]


@njit(cache=True)
def heap_push(hf, hg, hn, size, q, f, g, node):
    """Push `(f, g, node)` on queue `q` (ordered as Python's tuples: f, then g, then node);
    the caller makes room (`size[q] < hf.shape[1]`)."""
    i = size[q]
    hf[q, i], hg[q, i], hn[q, i] = f, g, node
    size[q] = i + 1
    while i > 0:
        parent = (i - 1) >> 1
        if _less(hf, hg, hn, q, i, parent):
            _swap(hf, hg, hn, q, i, parent)
            i = parent
        else:
            break


@njit(cache=True)
def heap_pop(hf, hg, hn, size, q):
    """Pop queue `q`'s least entry: `(f, g, node)`."""
    n = size[q] - 1
    f, g, node = hf[q, 0], hg[q, 0], hn[q, 0]
    hf[q, 0], hg[q, 0], hn[q, 0] = hf[q, n], hg[q, n], hn[q, n]
    size[q] = n
    i = 0
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        best = left
        if left + 1 < n and _less(hf, hg, hn, q, left + 1, left):
            best = left + 1
        if _less(hf, hg, hn, q, best, i):
            _swap(hf, hg, hn, q, best, i)
            i = best
        else:
            break
    return f, g, node


# ---------------------------------------------------------------- estimates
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


# ---------------------------------------------------------------- the search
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


# ---------------------------------------------------------------- callbacks
class Callbacks:
    """What the compiled search asks of Python (see the module's docstring): `exact(member,
    x, y, theta) -> metres`, `departure(parent_pose, samples, pose, mode) -> 0 refused, 1 clear,
    2 clear and still departing`, `switch(node, pose, mode, parents, flags) -> (ok, extra)`,
    `out_of_time() -> bool`. One is current while a search runs (`using`)."""

    def exact(self, member, x, y, theta):
        raise NotImplementedError

    def departure(self, parent_pose, samples, pose, mode):
        raise NotImplementedError

    def switch(self, node, pose, mode, parents, flags):
        raise NotImplementedError

    def out_of_time(self):
        return False


_CURRENT: list[Callbacks] = []


class using:
    """`with using(callbacks):` makes them the current ones for the searches inside."""

    def __init__(self, callbacks: Callbacks):
        self.callbacks = callbacks

    def __enter__(self):
        _CURRENT.append(self.callbacks)

    def __exit__(self, *exc):
        _CURRENT.pop()


def _exact(member, x, y, theta):
    return float(_CURRENT[-1].exact(int(member), float(x), float(y), float(theta)))


def _departure(parent_pose, samples, pose, mode):
    return int(_CURRENT[-1].departure(parent_pose.copy(), samples.copy(), pose.copy(), int(mode)))


def _switch(node, pose, mode, parents, flags):
    ok, extra = _CURRENT[-1].switch(int(node), pose.copy(), int(mode), parents, flags)
    return int(bool(ok)), float(extra)


def _out_of_time():
    return int(bool(_CURRENT[-1].out_of_time()))


# Each object-mode call sits in a function of its own: numba lowers them wrongly inside the
# search's loop.
@njit(cache=True)
def _ask_exact(member, x, y, theta):
    with objmode(d="float64"):
        d = _exact(member, x, y, theta)
    return d


@njit(cache=True)
def _ask_departure(parent_pose, samples, pose, mode):
    with objmode(answer="int64"):
        answer = _departure(parent_pose, samples, pose, mode)
    return answer


@njit(cache=True)
def _ask_switch(node, pose, mode, parents, flags):
    with objmode(ok="int64", extra="float64"):
        ok, extra = _switch(node, pose, mode, parents, flags)
    return ok, extra


@njit(cache=True)
def _ask_out_of_time():
    with objmode(late="int64"):
        late = _out_of_time()
    return late


# ---------------------------------------------------------------- checks
# `tabs`, the checkers' tables: (dists, insides, upper, lower, margin, radius, first, count):
# per member (one checker; a mode whose arm may take several configurations has several, a
# pose clear where it is clear for each) its flat `(A * H * W)` tabulated distance and
# obstacle-inside table, its bounds (`upper_m`, `lower_m`), a motion's margin and its radius;
# per mode the first member and the count. `certs`, per member its kept exact distances:
# (heads, nexts, datas, counts), each count a one-element array of the store's own.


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
def decide(poses, n, m, margin, stop_early, radius, certs, par, ipar, ok):
    """Per pose of `poses[:n]` for member `m`: whether its exact distance keeps `margin`,
    into `ok`, decided by the kept exact distances where they can, else by Coal (each
    measured distance kept). With `stop_early`, stops at the first pose that does not;
    returns whether all did."""
    heads, nexts, datas, counts = certs
    head, nxt, data = heads[m], nexts[m], datas[m]
    have_last = False
    lx = ly = lt = ld = 0.0
    every = True
    for i in range(n):
        x, y, theta = poses[i, 0], poses[i, 1], poses[i, 2]
        v = -1
        if have_last:
            v = _one_verdict(x, y, theta, lx, ly, lt, ld, radius, margin)
        if v < 0:
            v = certificate_verdict(x, y, theta, radius, margin, head, nxt, data, par, ipar)
        if v < 0:
            d = _ask_exact(m, x, y, theta)
            lx, ly, lt, ld, have_last = x, y, theta, d, True
            kept = counts[m]
            if kept[0] < len(data):
                kept[0] = add_certificate(x, y, theta, d, head, nxt, data, kept[0], par, ipar)
            v = 1 if d >= margin else 0
        ok[i] = v == 1
        if v == 0:
            every = False
            if stop_early:
                break
    return every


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


# ---------------------------------------------------------------- the analytic expansion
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


# ---------------------------------------------------------------- the search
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
    wd = np.empty(total)
    wset = np.empty(total, np.bool_)
    short = np.empty(total)
    sub = np.empty((total, 3))
    d1 = np.empty(total)
    s1 = np.empty(total, np.bool_)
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
            flags = flags_a[: counters[C_NODES]]
            ok, extra = _ask_switch(node, pose, mode, parents, flags)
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
            for i in range(n):
                sub[i, 0], sub[i, 1], sub[i, 2] = (
                    world[lo + i, 0],
                    world[lo + i, 1],
                    world[lo + i, 2],
                )
            refused[k] = screen_motion(sub, n, mode, tabs, par, ipar, d1, s1)
            for i in range(n):
                wd[lo + i] = d1[i]
                wset[lo + i] = s1[i]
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
    from numba.typed import List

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
        List([np.ones(cells)]),
        List([np.zeros(cells, np.bool_)]),
        one * 0.1,
        one * 0.1,
        one * 0.1,
        one,
        np.zeros(1, np.int64),
        np.ones(1, np.int64),
    )
    certs = (
        List([np.full(3 * 3 * 16, -1, np.int64)]),
        List([np.zeros(8, np.int64)]),
        List([np.zeros((8, 4))]),
        List([np.zeros(1, np.int64)]),
    )
    field = np.zeros(cells)
    field.flags.writeable = False
    fields = (List([field]), np.full(1, np.inf), List([field[:9]]))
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
