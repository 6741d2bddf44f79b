"""Exact distances kept to decide the poses near them, for the SE(2) search's check.

Each exact distance `d` measured at a pose `P` decides every pose within
`e = |position - P| + R |heading - P's|` of `P` (the distance is 1-Lipschitz in position and
R-Lipschitz in heading, R the footprint's radius) when `d - e >= margin` (clear) or
`d + e < margin` (not clear), so what is kept changes how many exact calls a check makes,
never its verdict. They are kept in buckets of position and heading sector, as linked
lists in arrays that the compiled search reads and adds to.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
from numba import njit

from npfield_wb.planning.compiled_callbacks import _ask_exact
from npfield_wb.planning.compiled_geometry import (
    P_BUCKET_M,
    P_SLOTS,
    P_X0,
    P_Y0,
    Q_BUCKET_COLS,
    Q_BUCKET_ROWS,
    Q_SECTORS,
    Q_SLOTS,
    wrap,
)
from npfield_wb.potential.pose_table import PoseTable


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
    e = math.hypot(x - px, y - py) + radius * abs(wrap(theta - pt))
    if d - e >= margin:
        return 1
    if d + e < margin:
        return 0
    return -1


@njit(cache=True)
def certificate_verdict(x, y, theta, radius, margin, head, nxt, data, span, par, ipar):
    """What the kept exact distances say of a pose: 1 clear, 0 not, -1 undecided. Its own
    bucket first, then the 26 around it, each skipped where none of its distances can
    decide the pose: every one lies at least the pose's gap to the bucket away, so it
    decides only where it exceeds the margin by that gap or falls short of it by that gap,
    and `span` holds each bucket's least and greatest distance. (A skip can only leave a
    pose to Coal, never change a verdict.)"""
    own = _bucket(x, y, theta, par, ipar)
    if own < 0:
        return -1
    sectors = ipar[Q_SECTORS]
    cols = ipar[Q_BUCKET_COLS]
    v = _bucket_verdict(head[own], x, y, theta, radius, margin, nxt, data)
    if v >= 0:
        return v
    cell, sector = own // sectors, own % sectors
    by, bx = cell // cols, cell % cols
    b = par[P_BUCKET_M]
    # The own bucket's edges: its neighbours lie beyond them.
    left = (bx - 1 + math.floor(par[P_X0] / b)) * b
    bottom = (by - 1 + math.floor(par[P_Y0] / b)) * b
    width = 2 * math.pi / sectors
    turned = theta + math.pi - sector * width
    for dx in (-1, 0, 1):
        gx = x - left if dx < 0 else (left + b - x if dx > 0 else 0.0)
        for dy in (-1, 0, 1):
            gy = y - bottom if dy < 0 else (bottom + b - y if dy > 0 else 0.0)
            gap_xy = math.hypot(max(gx, 0.0), max(gy, 0.0))
            for ds in (-1, 0, 1):
                if dx == 0 and dy == 0 and ds == 0:
                    continue
                cx, cy = bx + dx, by + dy
                if not (0 <= cx < cols and 0 <= cy < ipar[Q_BUCKET_ROWS]):
                    continue
                at = (cy * cols + cx) * sectors + (sector + ds) % sectors
                gt = turned if ds < 0 else (width - turned if ds > 0 else 0.0)
                gap = gap_xy + radius * max(gt, 0.0)
                if span[at, 1] < margin + gap and span[at, 0] >= margin - gap:
                    continue
                v = _bucket_verdict(head[at], x, y, theta, radius, margin, nxt, data)
                if v >= 0:
                    return v
    return -1


@njit(cache=True)
def _bucket_verdict(first, x, y, theta, radius, margin, nxt, data):
    """The first verdict (1 clear, 0 not) of the distances linked from `first`, else -1."""
    k = first
    while k >= 0:
        v = _one_verdict(
            x, y, theta, data[k, 0], data[k, 1], data[k, 2], data[k, 3], radius, margin
        )
        if v >= 0:
            return v
        k = nxt[k]
    return -1


@njit(cache=True)
def add_certificate(x, y, theta, d, head, nxt, data, span, count, par, ipar):
    """Keep an exact distance (room for it must be there: `count < len(data)`). Returns the
    new count."""
    data[count, 0], data[count, 1], data[count, 2], data[count, 3] = x, y, theta, d
    at = _bucket(x, y, theta, par, ipar)
    if at >= 0:
        nxt[count] = head[at]
        head[at] = count
        span[at, 0] = min(span[at, 0], d)
        span[at, 1] = max(span[at, 1], d)
    else:
        nxt[count] = -1
    return count + 1


@njit(cache=True)
def decide(poses, n, m, margin, stop_early, radius, certs, par, ipar, ok):
    """Per pose of `poses[:n]` for member `m`: whether its exact distance keeps `margin`,
    into `ok`, decided by the kept exact distances where they can, else by Coal (each
    measured distance kept). With `stop_early`, stops at the first pose that does not;
    returns whether all did."""
    heads, nexts, datas, counts, spans = certs
    head, nxt, data, span = heads[m], nexts[m], datas[m], spans[m]
    have_last = False
    lx = ly = lt = ld = 0.0
    every = True
    for i in range(n):
        x, y, theta = poses[i, 0], poses[i, 1], poses[i, 2]
        v = -1
        if have_last:
            v = _one_verdict(x, y, theta, lx, ly, lt, ld, radius, margin)
        if v < 0:
            v = certificate_verdict(x, y, theta, radius, margin, head, nxt, data, span, par, ipar)
        if v < 0:
            d = _ask_exact(m, x, y, theta)
            lx, ly, lt, ld, have_last = x, y, theta, d, True
            if counts[m] < len(data):
                counts[m] = add_certificate(
                    x, y, theta, d, head, nxt, data, span, counts[m], par, ipar
                )
            v = 1 if d >= margin else 0
        ok[i] = v == 1
        if v == 0:
            every = False
            if stop_early:
                break
    return every


class Certificates:
    """The exact distances measured so far, `(x, y, theta, distance)`, kept in buckets of
    position (`bucket_m` square) and heading (`sectors` of the circle), as arrays the
    compiled search reads and adds to (`planning.search_core`): a lookup scans the 3 x 3 x 3
    buckets around a pose. Each distance decides the poses near it (see the module's
    docstring), so what is kept changes how many exact calls a check makes, never its
    verdict.

    Args:
        table: the pose table whose cells the buckets cover (with a bucket's border).
        bucket_m: side of a bucket, metres.
        sectors: heading sectors.
    """

    def __init__(self, table: PoseTable, bucket_m: float, sectors: int):
        _, h, w = table.distance.shape
        self.par = np.zeros(P_SLOTS)
        self.ipar = np.zeros(Q_SLOTS, np.int64)
        self.par[P_X0], self.par[P_Y0] = table.x0, table.y0
        self.par[P_BUCKET_M] = bucket_m
        self.ipar[Q_SECTORS] = sectors
        self.ipar[Q_BUCKET_COLS] = math.ceil(w * table.resolution / bucket_m) + 3
        self.ipar[Q_BUCKET_ROWS] = math.ceil(h * table.resolution / bucket_m) + 3
        buckets = int(self.ipar[Q_BUCKET_COLS] * self.ipar[Q_BUCKET_ROWS] * sectors)
        self.head = np.full(buckets, -1, np.int64)
        self.span = np.tile([np.inf, -np.inf], (buckets, 1))  # per bucket: least, greatest
        self.next = np.empty(0, np.int64)
        self.data = np.empty((0, 4))
        self.kept = np.zeros(1, np.int64)  # how many are kept, shared with the compiled code
        self.in_use = False  # a search holds the arrays: they must not be replaced

    @property
    def count(self) -> int:
        return int(self.kept[0])

    def reserve(self, more: int) -> None:
        """Room for `more` distances beyond those kept (the arrays double as they fill), where
        no search holds them; a check made while one does keeps what fits."""
        need = self.count + more
        if need <= len(self.data) or self.in_use:
            return
        size = max(need, 2 * len(self.data), 1024)
        grown = np.empty((size, 4))
        grown[: self.count] = self.data[: self.count]
        linked = np.empty(size, np.int64)
        linked[: self.count] = self.next[: self.count]
        self.data, self.next = grown, linked

    @staticmethod
    def as_members(stores: list[Certificates]) -> tuple[tuple, Callable[[], None]]:
        """The stores as the compiled code takes them (`search_core`'s `certs`: each array
        with a first axis of one row per store), and what to call when it is done. One store
        is handed over as views of its own arrays; several are stacked, and the call writes
        what the compiled code added back into them."""
        if len(stores) == 1:
            one = stores[0]
            arrays = (one.head[None], one.next[None], one.data[None], one.kept, one.span[None])
            return arrays, lambda: None
        size = max(len(store.data) for store in stores)
        heads = np.stack([store.head for store in stores])
        nexts = np.zeros((len(stores), size), np.int64)
        datas = np.zeros((len(stores), size, 4))
        for row, store in enumerate(stores):
            nexts[row, : store.count] = store.next[: store.count]
            datas[row, : store.count] = store.data[: store.count]
        kept = np.array([store.count for store in stores], np.int64)
        spans = np.stack([store.span for store in stores])

        def write_back() -> None:
            for row, store in enumerate(stores):
                store.head, store.next, store.data = heads[row], nexts[row], datas[row]
                store.kept, store.span = kept[row : row + 1], spans[row]

        return (heads, nexts, datas, kept, spans), write_back
