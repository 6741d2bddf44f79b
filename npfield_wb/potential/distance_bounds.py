"""The compiled parts of the whole-body distance's branch-and-bound (numba): the obstacle
boxes near a point, the lower bounds of every (piece, box) pair's distance, and the pairs
taken least bound first, each bound tightened the first time its pair comes up.

A pair's first bound is the gap between the 2D bounding boxes of the piece's shadow and the
box (minus the smaller overlap where they overlap). Where the shadow's convex ring and the box
are apart (a separating axis among the box's and the ring's edge normals), the bound is raised
to their exact 2D distance: the boxes are tall, so that is the piece's distance to the box.
Every bound has `slack` taken off for the inscribed rings of round pieces, so each is a lower
bound of Coal's distance and the branch-and-bound stays exact; a tighter one only lets it
stop after fewer pairs.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit


@njit(cache=True)
def _near_boxes(x, y, radius, b, corner, shape, starts, items, stamp):
    """The boxes listed in the buckets that the square of half-side `radius` round `(x, y)`
    overlaps, each once, ascending (`stamp` marks those found with a new tag each call)."""
    tag = stamp[-1] + 1
    stamp[-1] = tag
    found = []
    for bx in range(math.floor((x - radius) / b), math.floor((x + radius) / b) + 1):
        cx = bx - corner[0]
        if not 0 <= cx < shape[0]:
            continue
        for by in range(math.floor((y - radius) / b), math.floor((y + radius) / b) + 1):
            cy = by - corner[1]
            if not 0 <= cy < shape[1]:
                continue
            cell = cx * shape[1] + cy
            for i in range(starts[cell], starts[cell + 1]):
                k = items[i]
                if stamp[k] != tag:
                    stamp[k] = tag
                    found.append(k)
    out = np.array(found, dtype=np.int64) if len(found) else np.empty(0, np.int64)
    out.sort()
    return out


@njit(cache=True)
def _pair_bounds(points, starts, cos_t, sin_t, x, y, boxes, candidates, slack):
    """Per (piece, candidate box) pair, flat (piece-major): a lower bound of their distance
    from the gap between their 2D bounding boxes when positive, and minus the smaller
    overlap (a bound on the penetration depth) when they overlap; less `slack`."""
    pieces = len(starts)
    k = len(candidates)
    bound = np.empty(pieces * k)
    for i in range(pieces):
        end = starts[i + 1] if i + 1 < pieces else len(points)
        lox = loy = np.inf
        hix = hiy = -np.inf
        for j in range(starts[i], end):
            wx = points[j, 0] * cos_t - points[j, 1] * sin_t
            wy = points[j, 0] * sin_t + points[j, 1] * cos_t
            lox, hix = min(lox, wx), max(hix, wx)
            loy, hiy = min(loy, wy), max(hiy, wy)
        lox, hix, loy, hiy = lox + x, hix + x, loy + y, hiy + y
        for c in range(k):
            box = boxes[candidates[c]]
            gx = max(box[0] - hix, lox - box[2])
            gy = max(box[1] - hiy, loy - box[3])
            if gx < 0 and gy < 0:
                value = max(gx, gy)
            else:
                value = math.hypot(max(gx, 0.0), max(gy, 0.0))
            bound[i * k + c] = value - slack
    return bound


@njit(cache=True)
def _ring_distance(ring, lo, n, cos_t, sin_t, x, y, box):
    """The 2D distance between a piece's convex ring `ring[lo:lo + n]` (counter-clockwise,
    base frame), placed at `(x, y)` and heading `(cos_t, sin_t)`, and the box `(xmin, ymin,
    xmax, ymax)`; -1 where a separating axis cannot be found (they may overlap)."""
    if n < 3:
        return -1.0
    px = np.empty(n)
    py = np.empty(n)
    for i in range(n):
        px[i] = ring[lo + i, 0] * cos_t - ring[lo + i, 1] * sin_t + x
        py[i] = ring[lo + i, 0] * sin_t + ring[lo + i, 1] * cos_t + y
    separated = False
    for i in range(n):
        ax, ay, bx, by = px[i], py[i], px[(i + 1) % n], py[(i + 1) % n]
        # Outward normal of a counter-clockwise edge: (dy, -dx).
        nx, ny = by - ay, -(bx - ax)
        edge = nx * ax + ny * ay
        least = min(
            nx * box[0] + ny * box[1],
            nx * box[2] + ny * box[1],
            nx * box[0] + ny * box[3],
            nx * box[2] + ny * box[3],
        )
        if least > edge:
            separated = True
            break
    if not separated:
        return -1.0
    best = np.inf
    for i in range(n):
        ax, ay, bx, by = px[i], py[i], px[(i + 1) % n], py[(i + 1) % n]
        # The ring's vertex to the box.
        gx = max(box[0] - ax, 0.0, ax - box[2])
        gy = max(box[1] - ay, 0.0, ay - box[3])
        best = min(best, math.hypot(gx, gy))
        # The box's corners to the ring's edge.
        ex, ey = bx - ax, by - ay
        length2 = ex * ex + ey * ey
        for cx, cy in ((box[0], box[1]), (box[2], box[1]), (box[0], box[3]), (box[2], box[3])):
            t = 0.0 if length2 == 0.0 else ((cx - ax) * ex + (cy - ay) * ey) / length2
            t = min(max(t, 0.0), 1.0)
            best = min(best, math.hypot(cx - (ax + t * ex), cy - (ay + t * ey)))
    return best


@njit(cache=True)
def _take_least(
    bound, refined, ring, ring_starts, ring_counts, cos_t, sin_t, x, y, boxes, candidates, slack
):
    """The pair of least bound not yet taken, `(index, bound)` (the first of equal ones),
    marked taken (inf); a pair's bound is raised to its ring's distance (less `slack`) the
    first time it is the least, and the least is then sought again. `(-1, inf)` when every
    pair is taken."""
    k = len(candidates)
    while True:
        at = np.argmin(bound)
        value = bound[at]
        if value == np.inf:
            return -1, np.inf
        if refined[at]:
            bound[at] = np.inf
            return at, value
        refined[at] = True
        piece, c = at // k, at % k
        d = _ring_distance(
            ring, ring_starts[piece], ring_counts[piece], cos_t, sin_t, x, y, boxes[candidates[c]]
        )
        if d >= 0.0 and d - slack > value:  # d < 0: no separating axis found
            bound[at] = d - slack


def warm_up() -> None:
    """Compile (or load from numba's cache) these functions on a tiny input, so that a timed
    caller does not pay for it."""
    box = np.array([[0.0, 0.0, 1.0, 1.0]])
    index = np.array([0], np.int64)
    _near_boxes(
        0.0,
        0.0,
        1.0,
        1.0,
        np.zeros(2, np.int64),
        np.ones(2, np.int64),
        np.array([0, 1]),
        index,
        np.zeros(2, np.int64),
    )
    ring = np.array([[2.0, 2.0], [3.0, 2.0], [3.0, 3.0]])
    bound = _pair_bounds(ring, index, 1.0, 0.0, 0.0, 0.0, box, index, 0.0)
    _take_least(
        bound,
        np.zeros(1, np.bool_),
        ring,
        index,
        np.array([3]),
        1.0,
        0.0,
        0.0,
        0.0,
        box,
        index,
        0.0,
    )
