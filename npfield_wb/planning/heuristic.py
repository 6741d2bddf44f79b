"""The SE(2) search's heuristics: a 2D cost-to-go, and the cost-to-go of a relaxed problem
over (heading, cell).

A 2D cost-to-go over cells free for some heading (what Nav2's Smac planner uses) calls a
passage open when the footprint fits it at one heading only, even where that heading cannot be
reached in front of it; the search then floods the pocket before the passage with every
heading before it learns otherwise. The relaxation here keeps the heading: its nodes are
(heading group, cell), its moves are a step to a neighbouring cell at the same heading and a
turn in place to a neighbouring heading group. A step across the heading costs
`lateral_factor` times more than one along it: a diff-drive base cannot slide sideways, but
the relaxation keeps such steps, so that no drivable path is lost to its coarse cells and
heading groups. A node is passable where some pose in it may be clear by the
table's bounds (`possible`), so every pose of a clear path lies on passable nodes and a start
with no finite cost-to-go has no path at all. Crossing a node costs its length times the
search's clearance term (`1 + clearance_weight * shortfall`, the shortfall below
`clearance_m` of the group's best tabulated distance), and times `uncertain_factor` where
some heading of the group is not `likely` clear: a group spans 30 degrees, and a passage that
only a few of its headings pass, each at another cell, is often no passage for one heading
held through it. The estimate, no longer a lower bound there, steers towards the room the
search will use.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from npfield_wb.errors import InputError
from npfield_wb.se2 import wrap_angle

# Steps to a neighbouring cell, each with its reverse: (dr, dc).
_STEPS = np.array([[0, 1], [1, 0], [1, 1], [1, -1], [0, -1], [-1, 0], [-1, -1], [-1, 1]])


class RelaxedCostToGo:
    """The relaxed problem for one set of masks; `field` gives the cost-to-go of a goal.

    Args:
        possible: `(A, H, W) bool`, per table heading and cell: some pose there may be clear.
        likely: `(A, H, W) bool`: the table's nominal distance calls it clear.
        distance: `(A, H, W)` metres, the tabulated distance.
        resolution: metres per cell.
        groups: heading groups (`A` must be a multiple): a group is passable where any of its
            headings, or the two headings next to it, is (so a pose that changes cell and
            group in one step still crosses passable nodes).
        rotation_cost_m: cost (metres) per radian turned in place.
        uncertain_factor: cost factor of nodes where some heading of the group is not
            `likely`.
        clearance_m, clearance_weight: the search's clearance term (`hybrid_astar`).
        lateral_factor: cost factor of a step to a neighbouring cell more than 45 degrees
            (and half a group) off the group's heading axis, forward or back: a diff-drive
            base does not slide sideways, and the digital line of a straight drive steps
            only to neighbours within 45 degrees of it.

    The graph is implicit (a node's factor, and per group the factor of each step), so
    building it costs what the per-node factors cost; `field` runs Dijkstra over it in
    compiled code. The fields of the latest goals are kept (`KEPT_GOALS`), so a replan to
    the same goal (from a stall, on the same map and arm) costs no Dijkstra.
    """

    KEPT_GOALS = 4

    def __init__(
        self,
        possible: np.ndarray,
        likely: np.ndarray,
        distance: np.ndarray,
        resolution: float,
        groups: int,
        rotation_cost_m: float,
        uncertain_factor: float,
        clearance_m: float,
        clearance_weight: float,
        lateral_factor: float,
    ):
        a, h, w = possible.shape
        if groups < 1 or a % groups:
            raise InputError(f"heuristic heading groups ({groups}) must divide {a} headings")
        self.groups, self.headings, self.shape = groups, a, (groups, h, w)
        best = distance.reshape(groups, a // groups, h, w).max(axis=1)
        factor = 1.0 + clearance_weight * np.clip(clearance_m - best, 0.0, clearance_m)
        every = likely.reshape(groups, a // groups, h, w).all(axis=1)
        factor *= np.where(every, 1.0, uncertain_factor)
        factor[~_grouped(possible, groups)] = np.inf
        self._factor = np.ascontiguousarray(factor).ravel()
        # Per group and step: its length, and the lateral factor of a step off the axis.
        lengths = np.array([resolution * math.hypot(dr, dc) for dr, dc in _STEPS[:4]])
        self._step_length = np.concatenate([lengths, lengths])
        lateral = np.stack(
            [np.where(self._aligned(dr, dc), 1.0, lateral_factor) for dr, dc in _STEPS[:4]],
            axis=1,
        )
        self._lateral = np.ascontiguousarray(np.concatenate([lateral, lateral], axis=1))
        self._turn = rotation_cost_m * 2 * math.pi / groups
        # With two groups or fewer, a turn to the next group and to the one before are the
        # same pair of nodes: one edge.
        self._both_ways = groups > 2
        self.resolution = resolution
        self.some_heading = possible.any(axis=0)
        """`(H, W) bool`: cells where some heading may be clear (the 2D estimate's)."""
        self._kept: dict[tuple[str, int], tuple[float, np.ndarray]] = {}

    def _aligned(self, dr: int, dc: int) -> np.ndarray:
        """`(groups,) bool`: the step `(dr, dc)` lies near each group's heading axis."""
        a, g = self.headings, self.groups
        centre = -math.pi + (2 * math.pi / a) * (np.arange(g) * a / g + (a / g - 1) / 2)
        off = abs(wrap_angle(math.atan2(dr, dc) - centre))
        return np.minimum(off, math.pi - off) <= math.pi / 4 + math.pi / g + 1e-9

    def node(self, heading_bin: int, row: int, col: int) -> int:
        """The flat node index of a table heading bin and a cell."""
        _, h, w = self.shape
        group = (heading_bin % self.headings) * self.groups // self.headings
        return (group * h + row) * w + col

    def field(self, goal_node: int, limit: float = np.inf) -> np.ndarray:
        """`(groups, H, W)` metres of relaxed travel to `goal_node` (`node`); inf beyond
        `limit` and where nothing passable leads. Read only: it may be kept for later.

        A field kept for the goal out to a limit at least `limit` gives this one exactly:
        a node's cost is at most `limit` exactly when its shortest path's is, and Dijkstra's
        cost of it does not depend on how far it runs."""
        kept = self._kept.get(("relaxed", goal_node))
        if kept is not None and kept[0] >= limit:
            values = kept[1]
            if kept[0] == limit:
                return values
            out = np.where(values <= limit, values, np.inf)
            out.flags.writeable = False
            return out
        g, h, w = self.shape
        out = _relaxed_dijkstra(
            self._factor,
            g,
            h,
            w,
            _STEPS,
            self._step_length,
            self._lateral,
            self._turn,
            self._both_ways,
            int(goal_node),
            float(limit),
        ).reshape(self.shape)
        self._keep(("relaxed", goal_node), limit, out)
        return out

    def flat_field(self, goal_cell: int) -> np.ndarray:
        """`(H, W)` metres: `cost_to_go_2d` to the cell `goal_cell` (flat index) through
        `some_heading` and the goal's own cell. Read only: it may be kept for later."""
        kept = self._kept.get(("flat", goal_cell))
        if kept is not None:
            return kept[1]
        free = self.some_heading.copy()
        free.flat[goal_cell] = True
        out = cost_to_go_2d(free, goal_cell, self.resolution)
        self._keep(("flat", goal_cell), np.inf, out)
        return out

    def _keep(self, key: tuple[str, int], limit: float, values: np.ndarray) -> None:
        values.flags.writeable = False
        self._kept.pop(key, None)
        self._kept[key] = (limit, values)
        while len(self._kept) > 2 * self.KEPT_GOALS:
            del self._kept[next(iter(self._kept))]


def _grouped(mask: np.ndarray, groups: int) -> np.ndarray:
    """`(groups, H, W)`: any heading of the group, or one next to it, is set."""
    widened = mask | np.roll(mask, 1, axis=0) | np.roll(mask, -1, axis=0)
    a, h, w = mask.shape
    return widened.reshape(groups, a // groups, h, w).any(axis=1)


def cost_to_go_2d(free: np.ndarray, goal_index: int, resolution: float) -> np.ndarray:
    """`(H, W)` metres of 8-connected travel to the cell of flat index `goal_index` through
    `free (H, W) bool` cells (inf elsewhere)."""
    h, w = free.shape
    factor = np.where(free, 1.0, np.inf).ravel()
    lengths = np.array([math.hypot(dr, dc) * resolution for dr, dc in _STEPS])
    out = _relaxed_dijkstra(
        factor,
        1,
        h,
        w,
        _STEPS,
        lengths,
        np.ones((1, 8)),
        0.0,
        False,
        int(goal_index),
        np.inf,
        turns=False,
    )
    return out.reshape(h, w)


@njit(cache=True)
def _push(heap_d, heap_n, size, d, n):
    i = size
    heap_d[i], heap_n[i] = d, n
    while i > 0:
        parent = (i - 1) >> 1
        if heap_d[parent] <= heap_d[i]:
            break
        heap_d[i], heap_d[parent] = heap_d[parent], heap_d[i]
        heap_n[i], heap_n[parent] = heap_n[parent], heap_n[i]
        i = parent
    return size + 1


@njit(cache=True)
def _pop(heap_d, heap_n, size):
    d, n = heap_d[0], heap_n[0]
    size -= 1
    heap_d[0], heap_n[0] = heap_d[size], heap_n[size]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= size:
            break
        best = left
        if left + 1 < size and heap_d[left + 1] < heap_d[left]:
            best = left + 1
        if heap_d[best] >= heap_d[i]:
            break
        heap_d[i], heap_d[best] = heap_d[best], heap_d[i]
        heap_n[i], heap_n[best] = heap_n[best], heap_n[i]
        i = best
    return d, n, size


@njit(cache=True)
def _relaxed_dijkstra(
    factor, groups, h, w, steps, lengths, lateral, turn, both_ways, goal, limit, turns=True
):
    """Dijkstra from `goal` over the nodes (group, row, col) of `factor (groups * H * W)`:
    a step to a neighbouring cell costs its length times the larger factor of its two
    nodes, times its group's lateral factor; a turn to the next group (or the one before)
    costs `turn` times the larger factor. Nodes of infinite factor are not entered; nodes
    farther than `limit` stay inf. The sums are those of SciPy's Dijkstra on the same
    edges (each node's cost is the least of its neighbours' plus the edge's), so the
    values are bit for bit what it gives."""
    size_n = groups * h * w
    dist = np.full(size_n, np.inf)
    done = np.zeros(size_n, np.bool_)
    if not np.isfinite(factor[goal]):
        # SciPy's Dijkstra starts from the goal even where no edge reaches it.
        dist[goal] = 0.0
        return dist
    cap = 1024
    heap_d = np.empty(cap)
    heap_n = np.empty(cap, np.int64)
    size = 0
    dist[goal] = 0.0
    size = _push(heap_d, heap_n, size, 0.0, goal)
    plane = h * w
    while size > 0:
        d, u, size = _pop(heap_d, heap_n, size)
        if done[u]:
            continue
        done[u] = True
        g = u // plane
        cell = u - g * plane
        r = cell // w
        c = cell - r * w
        fu = factor[u]
        for s in range(len(steps) + (2 if turns else 0)):
            if s < len(steps):
                rr, cc = r + steps[s, 0], c + steps[s, 1]
                if not (0 <= rr < h and 0 <= cc < w):
                    continue
                v = g * plane + rr * w + cc
                weight = lengths[s] * max(fu, factor[v]) * lateral[g, s]
            else:
                if s == len(steps) + 1 and not both_ways:
                    continue
                gg = (g + 1) % groups if s == len(steps) else (g - 1) % groups
                if gg == g:
                    continue
                v = gg * plane + cell
                weight = turn * max(fu, factor[v])
            if done[v] or not weight < np.inf:
                continue
            nd = d + weight
            if nd <= limit and nd < dist[v]:
                dist[v] = nd
                if size == cap:
                    cap *= 2
                    grown_d = np.empty(cap)
                    grown_n = np.empty(cap, np.int64)
                    grown_d[:size] = heap_d[:size]
                    grown_n[:size] = heap_n[:size]
                    heap_d, heap_n = grown_d, grown_n
                size = _push(heap_d, heap_n, size, nd, v)
    return dist
