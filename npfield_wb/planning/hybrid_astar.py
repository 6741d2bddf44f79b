"""Hybrid-A* over SE(2) for a differential-drive base and the footprint its arm gives it.

Why Hybrid-A* rather than a state lattice: the footprint changes with the arm, so precomputed
lattice primitives would still need their swept cells re-checked for every arm configuration,
while Hybrid-A* keeps continuous poses (no snapping error in the path itself), needs only
short primitives, and reaches the goal exactly through analytic expansions. Its bins (cell and
heading) only decide which poses count as already visited, as in Nav2's Smac Hybrid-A*.

The search (one concept per module, as nav2_smac_planner keeps them): the collision checker is
`planning.se2_collision`, the motions are `planning.motion_primitives`, and this module holds
the costs, the heuristic and the search.

- Motions: forward and reverse straight segments and arcs, rotations in place (a Husky is
  skid-steered), each checked at every intermediate pose (at most 2 cm / 0.02 rad apart).
- Cost: driven length, times `reverse_penalty` in reverse; `turn_penalty` per radian turned
  while driving and `rotation_cost_m` per radian turned in place; `change_penalty_m` per
  change of direction of travel (a cusp); and `clearance_weight` times how far below
  `clearance_m` the tabulated distance is, per metre.
- Heuristic: the larger of a 2D Dijkstra cost-to-go over cells free for some heading and the
  straight-line distance (within the goal tolerance of its position: the cost of the turn in
  place still needed to the goal heading), times `heuristic_weight`.
- Lazy checking: a motion the table refuses is dropped when it is made; the rest of its check
  (the Coal part) runs only when the search pops the pose it leads to.
- Analytic expansion: rotate, drive straight (forward or in reverse), rotate to the goal
  heading, tried as the search goes; the goal pose is then reached exactly.

The result lists poses with headings and the direction of travel of the motion that reached
each pose, so cusps and rotations in place are explicit.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from npfield_wb.errors import InputError, require_positive
from npfield_wb.planning.motion_primitives import (
    FORWARD,
    REVERSE,
    ROTATE,
    arc_samples,
    diff_drive_primitives,
)
from npfield_wb.planning.se2_collision import AllOfCheckers, FootprintCollisionChecker
from npfield_wb.se2 import transform_points, wrap_angle

OUTCOMES = ("found", "no_path", "start_in_collision", "goal_in_collision", "budget")


@dataclass(frozen=True)
class HybridAStarConfig:
    """Settings of the SE(2) search.

    Attributes:
        step_m: driven length of one straight or arc motion.
        turn_rad: heading change of one arc (its radius is `step_m / turn_rad`).
        rotate_rad: heading change of one rotation in place.
        reverse: plan reverse motions (False: forward and rotations in place only, for a
            follower that drives forward).
        reverse_penalty: factor on the length driven in reverse.
        turn_penalty: cost (metres) per radian turned while driving.
        rotation_cost_m: cost (metres) per radian turned in place.
        change_penalty_m: cost (metres) of each change of direction of travel.
        clearance_m: below this tabulated distance a motion pays the clearance term.
        clearance_weight: cost per metre driven per metre below `clearance_m`.
        analytic_every: try the analytic expansion every this many expansions (and always
            within `analytic_radius_m` of the goal).
        analytic_radius_m: see `analytic_every`.
        goal_tolerance_m: a pose this close to the goal position, within `goal_tolerance_rad`
            of its heading, ends the search.
        goal_tolerance_rad: see `goal_tolerance_m`.
        max_expansions: the search gives up after this many expansions (outcome `budget`).
        heuristic_weight: factor on the heuristic (above 1: faster, no longer optimal).
        heading_bins: heading bins of the search's visited set (the table's headings are the
            collision check's).
    """

    step_m: float = 0.2
    turn_rad: float = math.radians(15.0)
    rotate_rad: float = math.radians(15.0)
    reverse: bool = True
    reverse_penalty: float = 2.0
    turn_penalty: float = 0.1
    rotation_cost_m: float = 0.15
    change_penalty_m: float = 0.5
    clearance_m: float = 0.3
    clearance_weight: float = 1.0
    analytic_every: int = 10
    analytic_radius_m: float = 1.0
    goal_tolerance_m: float = 0.1
    goal_tolerance_rad: float = 0.15
    max_expansions: int = 200_000
    heuristic_weight: float = 1.0
    heading_bins: int = 72

    def __post_init__(self):
        positive = ("step_m", "turn_rad", "rotate_rad", "goal_tolerance_m", "goal_tolerance_rad")
        require_positive(self, (*positive, "heuristic_weight"), "SE(2) planner")
        if self.reverse_penalty < 1:
            raise InputError("SE(2) planner setting reverse_penalty must be at least 1")


@dataclass
class SE2Path:
    """A planned SE(2) path.

    Attributes:
        outcome: one of `OUTCOMES`.
        poses: `(K, 3)` world `x, y` metres, `theta` radians, from start to goal.
        direction: `(K,)` the direction of travel that reached each pose (`1` forward, `-1`
            reverse, `0` rotation in place; the start's is 0).
        cost: the path's cost (metres).
        expansions: nodes expanded.
        planning_s: wall-clock seconds of the search (the checker's tables excluded).
    """

    outcome: str
    poses: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    direction: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    cost: float = math.inf
    expansions: int = 0
    planning_s: float = 0.0

    @property
    def found(self) -> bool:
        return self.outcome == "found"

    @property
    def cusps(self) -> int:
        """Changes between forward and reverse travel along the path."""
        moving = self.direction[self.direction != ROTATE]
        return int(np.count_nonzero(moving[1:] != moving[:-1]))


def cost_to_go_2d(free: np.ndarray, goal_cell: tuple[int, int], resolution: float) -> np.ndarray:
    """`(H, W)` metres of 8-connected travel to `goal_cell` through `free` cells (inf elsewhere)."""
    h, w = free.shape
    index = np.arange(h * w).reshape(h, w)
    rows, cols, costs = [], [], []
    for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
        # Cell (i, j) and its neighbour (i + dr, j + dc), both inside the grid.
        ra, ca = slice(max(0, -dr), h - max(0, dr)), slice(max(0, -dc), w - max(0, dc))
        rb = slice(ra.start + dr, ra.stop + dr)
        cb = slice(ca.start + dc, ca.stop + dc)
        both = free[ra, ca] & free[rb, cb]
        rows.append(index[ra, ca][both])
        cols.append(index[rb, cb][both])
        costs.append(np.full(int(both.sum()), math.hypot(dr, dc) * resolution))
    rows, cols, costs = np.concatenate(rows), np.concatenate(cols), np.concatenate(costs)
    graph = coo_matrix((costs, (rows, cols)), shape=(h * w, h * w)).tocsr()
    out = dijkstra(graph, directed=False, indices=index[goal_cell])
    return out.reshape(h, w)


class HybridAStar:
    """The SE(2) search for one arm configuration (one collision checker).

    Args:
        checker: the conservative pose check (and its pose table).
        config: search settings.
    """

    def __init__(
        self,
        checker: FootprintCollisionChecker | AllOfCheckers,
        config: HybridAStarConfig | None = None,
    ):
        self.checker = checker
        self.config = config or HybridAStarConfig()
        c, cc = self.config, checker.config
        self.primitives = diff_drive_primitives(
            c.step_m, c.turn_rad, c.rotate_rad, cc.step_m, cc.step_rad, c.reverse
        )
        self._headings = c.heading_bins
        self._relative = np.vstack([p.samples for p in self.primitives])
        self._counts = np.array([len(p.samples) for p in self.primitives])
        self._motion_of = np.repeat(np.arange(len(self.primitives)), self._counts)
        self._starts = np.concatenate([[0], np.cumsum(self._counts)[:-1]])

    # ------------------------------------------------------------------ helpers
    def _cell(self, pose) -> tuple[int, int]:
        """(row, col) of the table cell (and of the heuristic's field) holding `pose`."""
        t = self.checker.table
        return round((pose[1] - t.y0) / t.resolution), round((pose[0] - t.x0) / t.resolution)

    def _bin(self, pose) -> tuple[int, int, int]:
        """The search's bin of `pose`: a map cell and a heading bin (a finer table does not
        make the bins finer)."""
        t, size = self.checker.table, self.checker.table.resolution * self.checker.config.refine
        k = round((float(wrap_angle(pose[2])) + math.pi) / (2 * math.pi / self._headings))
        row = math.floor((pose[1] - t.y0 + t.resolution / 2) / size)
        col = math.floor((pose[0] - t.x0 + t.resolution / 2) / size)
        return row, col, k % self._headings

    def _shortfall(self, table_distance: np.ndarray) -> np.ndarray:
        """Metres each tabulated distance lies below `clearance_m` (0 to `clearance_m`)."""
        c = self.config
        return np.clip(c.clearance_m - table_distance, 0.0, c.clearance_m)

    def _clearance_cost(self, mean_shortfall: float, length: float) -> float:
        """Cost (metres) of driving `length` (rotations count as 5 cm) at this mean shortfall."""
        return self.config.clearance_weight * float(mean_shortfall) * max(length, 0.05)

    def _heuristic(self, pose, goal, field2d) -> float:
        row, col = self._cell(pose)
        h, w = field2d.shape
        grid_h = field2d[row, col] if 0 <= row < h and 0 <= col < w else math.inf
        dist = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        if dist < self.config.goal_tolerance_m:
            turn = abs(float(wrap_angle(goal[2] - pose[2])))
            euclid = self.config.rotation_cost_m * max(0.0, turn - self.config.goal_tolerance_rad)
        else:
            euclid = dist
        return max(float(grid_h), euclid)

    def _analytic(self, pose, goal) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Rotate, drive straight (forward or in reverse), rotate: samples, directions, cost."""
        c, cc = self.config, self.checker.config
        dx, dy = goal[0] - pose[0], goal[1] - pose[1]
        dist = math.hypot(dx, dy)
        best = None
        for direction in (FORWARD, REVERSE) if c.reverse else (FORWARD,):
            if dist < 1e-9:
                facing = pose[2]
            else:
                facing = math.atan2(dy, dx) + (0.0 if direction == FORWARD else math.pi)
            turn1 = float(wrap_angle(facing - pose[2]))
            turn2 = float(wrap_angle(goal[2] - facing))
            parts, dirs = [], []
            start = np.asarray(pose, dtype=float)
            for length, turn, kind in (
                (0.0, turn1, ROTATE),
                (direction * dist, 0.0, direction),
                (0.0, turn2, ROTATE),
            ):
                if abs(length) < 1e-9 and abs(turn) < 1e-9:
                    continue
                rel = arc_samples(length, turn, cc.step_m, cc.step_rad)
                world = _compose(start, rel)
                parts.append(world)
                dirs.append(np.full(len(world), kind))
                start = world[-1]
            if not parts:
                continue
            samples = np.vstack(parts)
            length_cost = dist * (1.0 if direction == FORWARD else c.reverse_penalty)
            cost = (
                length_cost
                + c.rotation_cost_m * (abs(turn1) + abs(turn2))
                + self._clearance_cost(
                    self._shortfall(self.checker.table_distance(samples)).mean(), dist
                )
            )
            if best is not None and cost >= best[2]:
                continue
            if self.checker.valid_motions(samples, np.zeros(len(samples), np.int64))[0]:
                best = (samples, np.concatenate(dirs), cost)
        return best

    # ------------------------------------------------------------------ search
    def plan(self, start, goal, budget_s: float | None = None) -> SE2Path:
        """A path from `start (3,)` to `goal (3,)` (world `x, y` metres, `theta` radians).

        `budget_s`: wall-clock seconds after which the search gives up (outcome `budget`).
        """
        began = time.perf_counter()
        c = self.config
        start = np.asarray(start, dtype=float)
        goal = np.asarray(goal, dtype=float)
        if start.shape != (3,) or goal.shape != (3,) or not np.all(np.isfinite([*start, *goal])):
            raise InputError("start and goal must be three finite numbers x, y, theta")

        def result(outcome, **kw):
            return SE2Path(outcome, planning_s=time.perf_counter() - began, **kw)

        if not self.checker.valid(start[None])[0]:
            return result("start_in_collision")
        if not self.checker.valid(goal[None])[0]:
            return result("goal_in_collision")
        gr, gc = self._cell(goal)
        free = self.checker.free_for_some_heading()
        h, w = free.shape
        if not (0 <= gr < h and 0 <= gc < w):
            return result("goal_in_collision")
        free[gr, gc] = True
        field2d = cost_to_go_2d(free, (gr, gc), self.checker.table.resolution)
        sr, sc = self._cell(start)
        if not (0 <= sr < h and 0 <= sc < w) or not np.isfinite(field2d[sr, sc]):
            return result("no_path")

        nodes = _Nodes(start)
        closed: set[tuple[int, int, int]] = set()
        heap = [(self._heuristic(start, goal, field2d), 0.0, 0)]
        expansions = 0
        while heap:
            _, g_node, node = heapq.heappop(heap)
            pose = nodes.poses[node]
            key = self._bin(pose)
            if key in closed:
                continue
            pending = nodes.pending[node]
            # Lazy: the exact part of a motion's check runs only for motions the search pops.
            if len(pending) and not self.checker.confirm(pending):
                continue
            closed.add(key)
            expansions += 1
            if expansions > c.max_expansions or (
                budget_s is not None and time.perf_counter() - began > budget_s
            ):
                return result("budget", expansions=expansions)
            near = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
            if near <= c.goal_tolerance_m and (
                abs(float(wrap_angle(goal[2] - pose[2]))) <= c.goal_tolerance_rad
            ):
                return self._path(node, nodes, g_node, expansions, began)
            if expansions % c.analytic_every == 0 or near <= c.analytic_radius_m:
                shot = self._analytic(pose, goal)
                if shot is not None:
                    samples, dirs, cost = shot
                    last = nodes.add(node, samples, dirs, int(dirs[-1]), np.empty((0, 3)))
                    return self._path(last, nodes, g_node + cost, expansions, began)
            self._expand(node, pose, g_node, goal, field2d, closed, heap, nodes)
        return result("no_path", expansions=expansions)

    def _expand(self, node, pose, g_node, goal, field2d, closed, heap, nodes) -> None:
        c = self.config
        arriving = nodes.arriving[node]
        world = _compose(pose, self._relative)
        refused, settled, distance = self.checker.screen(world, self._motion_of)
        clearance = np.add.reduceat(self._shortfall(distance), self._starts) / self._counts
        offset = 0
        for k, (prim, bad) in enumerate(zip(self.primitives, refused, strict=True)):
            n = len(prim.samples)
            rows = slice(offset, offset + n)
            offset += n
            if bad:
                continue
            samples = world[rows]
            end = samples[-1]
            if self._bin(end) in closed:
                continue
            if prim.direction == ROTATE:
                step = c.rotation_cost_m * abs(prim.turn_rad)
            else:
                factor = 1.0 if prim.direction == FORWARD else c.reverse_penalty
                step = prim.length_m * factor + c.turn_penalty * abs(prim.turn_rad)
                if arriving != ROTATE and arriving != prim.direction:
                    step += c.change_penalty_m
            step += self._clearance_cost(clearance[k], prim.length_m)
            cost = g_node + step
            heading = prim.direction if prim.direction != ROTATE else arriving
            child = nodes.add(
                node, samples, np.full(n, prim.direction), heading, samples[~settled[rows]]
            )
            f = cost + c.heuristic_weight * self._heuristic(end, goal, field2d)
            heapq.heappush(heap, (f, cost, child))

    def _path(self, node, nodes, cost, expansions, began) -> SE2Path:
        chain = []
        while node != -1:
            chain.append((nodes.samples[node], nodes.directions[node]))
            node = nodes.parents[node]
        chain.reverse()
        return SE2Path(
            "found",
            poses=np.vstack([s for s, _ in chain]),
            direction=np.concatenate([d for _, d in chain]).astype(np.int64),
            cost=float(cost),
            expansions=expansions,
            planning_s=time.perf_counter() - began,
        )


class _Nodes:
    """The search tree: per node its parent, the motion that reached it, and what of that
    motion's check is still to be done when it is popped."""

    def __init__(self, start: np.ndarray):
        self.poses = [start]
        self.parents = [-1]
        self.samples = [start[None]]
        self.directions = [np.zeros(1, np.int64)]
        self.arriving = [ROTATE]
        self.pending = [np.empty((0, 3))]

    def add(self, parent, samples, directions, arriving, pending) -> int:
        self.poses.append(samples[-1])
        self.parents.append(parent)
        self.samples.append(samples)
        self.directions.append(directions)
        self.arriving.append(arriving)
        self.pending.append(pending)
        return len(self.poses) - 1


def _compose(pose, relative: np.ndarray) -> np.ndarray:
    """`(K, 3)` world poses of `relative (K, 3)` poses taken from `pose (3,)`."""
    pose = np.asarray(pose, dtype=float)
    out = np.empty_like(relative)
    out[:, :2] = transform_points(relative[:, :2], pose)
    out[:, 2] = wrap_angle(pose[2] + relative[:, 2])
    return out
