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
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import dijkstra

from npfield_wb.errors import InputError


class RelaxedCostToGo:
    """The relaxed problem's graph for one set of masks; `field` gives the cost-to-go of a goal.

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
    """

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
        index = np.arange(groups * h * w).reshape(self.shape)
        turn = rotation_cost_m * 2 * math.pi / groups
        rows, cols, costs = [], [], []
        for dk, dr, dc, length in (
            (0, 0, 1, resolution),
            (0, 1, 0, resolution),
            (0, 1, 1, resolution * math.sqrt(2)),
            (0, 1, -1, resolution * math.sqrt(2)),
            (1, 0, 0, turn),
        ):
            ra, ca, rb, cb = _neighbours(h, w, dr, dc)
            # The neighbour's heading group wraps around the turn (a roll copies even by 0).
            other_index = (np.roll(index, -dk, axis=0) if dk else index)[:, rb, cb]
            other_factor = (np.roll(factor, -dk, axis=0) if dk else factor)[:, rb, cb]
            cost = length * np.maximum(factor[:, ra, ca], other_factor)
            if not dk:
                cost *= np.where(self._aligned(dr, dc), 1.0, lateral_factor)[:, None, None]
            keep = np.isfinite(cost)
            rows.append(index[:, ra, ca][keep])
            cols.append(other_index[keep])
            costs.append(cost[keep])
        size = groups * h * w
        self._graph: csr_matrix = coo_matrix(
            (np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))),
            shape=(size, size),
        ).tocsr()

    def _aligned(self, dr: int, dc: int) -> np.ndarray:
        """`(groups,) bool`: the step `(dr, dc)` lies near each group's heading axis."""
        a, g = self.headings, self.groups
        centre = -math.pi + (2 * math.pi / a) * (np.arange(g) * a / g + (a / g - 1) / 2)
        off = np.abs((math.atan2(dr, dc) - centre + math.pi) % (2 * math.pi) - math.pi)
        return np.minimum(off, math.pi - off) <= math.pi / 4 + math.pi / g + 1e-9

    def node(self, heading_bin: int, row: int, col: int) -> int:
        """The flat node index of a table heading bin and a cell."""
        _, h, w = self.shape
        group = (heading_bin % self.headings) * self.groups // self.headings
        return (group * h + row) * w + col

    def field(self, goal_node: int, limit: float = np.inf) -> np.ndarray:
        """`(groups, H, W)` metres of relaxed travel to `goal_node` (`node`); inf beyond
        `limit` and where nothing passable leads."""
        out = dijkstra(self._graph, directed=False, indices=goal_node, limit=limit)
        return out.reshape(self.shape)


def _neighbours(h: int, w: int, dr: int, dc: int) -> tuple[slice, slice, slice, slice]:
    """Row and column slices of the cells of an `(h, w)` grid whose neighbour `(dr, dc)` away
    is inside it, and of those neighbours."""
    ra, ca = slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc))
    return ra, ca, slice(ra.start + dr, ra.stop + dr), slice(ca.start + dc, ca.stop + dc)


def _grouped(mask: np.ndarray, groups: int) -> np.ndarray:
    """`(groups, H, W)`: any heading of the group, or one next to it, is set."""
    widened = mask | np.roll(mask, 1, axis=0) | np.roll(mask, -1, axis=0)
    a, h, w = mask.shape
    return widened.reshape(groups, a // groups, h, w).any(axis=1)


def cost_to_go_2d(free: np.ndarray, goal_index: int, resolution: float) -> np.ndarray:
    """`(H, W)` metres of 8-connected travel to the cell of flat index `goal_index` through
    `free (H, W) bool` cells (inf elsewhere)."""
    h, w = free.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols, costs = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        ra, ca, rb, cb = _neighbours(h, w, dr, dc)
        both = free[ra, ca] & free[rb, cb]
        rows.append(index[ra, ca][both])
        cols.append(index[rb, cb][both])
        costs.append(np.full(int(both.sum()), math.hypot(dr, dc) * resolution))
    graph = coo_matrix(
        (np.concatenate(costs), (np.concatenate(rows), np.concatenate(cols))), shape=(h * w,) * 2
    ).tocsr()
    return dijkstra(graph, directed=False, indices=goal_index).reshape(h, w)
