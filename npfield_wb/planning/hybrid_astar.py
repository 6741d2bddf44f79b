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
- Heuristics, two, each the larger of a cost-to-go and the straight-line distance (within
  the goal tolerance of its position: the cost of the turn in place still needed to the goal
  heading), times `heuristic_weight`:
  the cost-to-go of a relaxed problem over (heading group, cell) (`planning.heuristic`: the
  footprint must fit at the heading it has, and sliding sideways costs extra), and the
  issue's 2D cost-to-go over cells where some heading may be clear. The 2D one alone calls a
  passage open that only a heading the robot cannot turn to in front of it passes, and the
  search then spent its budget in the pocket before it; the relaxed one alone can prefer a
  passage it calls open within the table's bounds that the exact check then closes
  (docs/benchmarks.md). The search keeps one queue per heuristic and pops them in turn, with
  one tree and one visited set (a multi-heuristic A*), so that where one misleads, the
  other still leads on (bench global: docs/benchmarks.md). A start that either relaxation
  cannot connect to the goal has no path (outcome `no_path`, at once).
- Lazy checking: a motion the table refuses is dropped when it is made; the rest of its check
  (the Coal part) runs only when the search pops the pose it leads to.
- Analytic expansion: rotate, drive straight (forward or in reverse), rotate to the goal
  heading, tried as the search goes; the goal pose is then reached exactly.

Arm modes (optional, `planning.arm_modes`): the search state then also holds the arm's mode,
carried or stowed. Each mode has its own checker and heuristics; a switch is a node at the
same base pose in the other mode, reached by an arm motion planned and checked there when the
search pops it. A pose's estimate is the least over the modes of that mode's estimate plus the
cheapest switches it needs to end carried (these unweighted, so that a weighted search does
not gain by switching early). The goal is reached only in the carried mode. A search that
starts carried first searches without switches for `StowConfig.carried_first_s`: where the
carried pose finds a way, the plan is the one the arm would have without stowing. Where the
search with switches runs out of budget, the part kept for it (`StowConfig.throughout_s`)
searches with the arm stowed throughout: stowed at the start, unstowed at the goal. Where
either finds a way that stows, the carried search goes on from where it stopped, with what
is left of the budget, and where it now finds a way, that is the plan (the one an
uninterrupted carried search finds): the arm is moved only where the carried pose finds no way
within the whole budget, less what the search that stows took.

The result lists poses with headings and the direction of travel of the motion that reached
each pose, so cusps and rotations in place are explicit, and with arm modes the mode of each
pose and the reconfigurations.
"""

from __future__ import annotations

import dataclasses
import heapq
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.planning.arm_modes import CARRIED, STOWED, ArmModes, Reconfiguration
from npfield_wb.planning.heuristic import RelaxedCostToGo, cost_to_go_2d
from npfield_wb.planning.motion_primitives import (
    FORWARD,
    REVERSE,
    ROTATE,
    arc_samples,
    diff_drive_primitives,
)
from npfield_wb.planning.se2_collision import AllOfCheckers, FootprintCollisionChecker
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.se2 import transform_points, wrap_angle

OUTCOMES = ("found", "no_path", "start_in_collision", "goal_in_collision", "budget")
_SETTLED = np.empty((0, 3))  # what is left to check of a motion the table settles (read only)
_SETTLED.flags.writeable = False


@dataclass(frozen=True)
class HybridAStarConfig:
    """Settings of the SE(2) search.

    Attributes:
        step_m: driven length of one straight or arc motion.
        turn_rad: heading change of one arc (its radius is `step_m / turn_rad`).
        rotate_rad: heading change of one rotation in place.
        fine_rotate_rad: heading change of a second, shorter rotation in place (0: none). The
            arcs and the longer rotation reach only headings a multiple of 15 degrees from the
            start's, and a passage the footprint fits within a few degrees of its axis may
            need one in between.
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
        heuristic_headings: heading groups of the relaxed problem (they must divide the
            table's headings): more are more informed and slower to compute.
        uncertain_factor: the relaxed problem's cost factor where some heading of a group is
            not clear by the table's nominal distance.
        lateral_factor: the relaxed problem's cost factor of a step across the heading.
        heuristic_reach: the relaxed cost-to-go is first computed only out to this factor
            times the start's straight-line distance to the goal (plus 2 m); beyond, the
            heuristic takes that reach, and where the start lies beyond it the whole field
            is computed.
        departure_m: a start closer than a motion's margin (a robot that stopped within a
            few centimetres of the margin, beside a wall) has its motions checked as finely
            as its distance needs (`FootprintCollisionChecker.confirm_departure`), and so
            does every pose reached from it while it stays that close, out to this far from
            the start; beyond, motions are checked as usual. 0: off.
    """

    step_m: float = 0.2
    turn_rad: float = math.radians(15.0)
    rotate_rad: float = math.radians(15.0)
    fine_rotate_rad: float = math.radians(5.0)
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
    heuristic_headings: int = 12
    uncertain_factor: float = 20.0
    heuristic_reach: float = 3.0
    lateral_factor: float = 20.0
    departure_m: float = 1.0

    def __post_init__(self):
        positive = ("step_m", "turn_rad", "rotate_rad", "goal_tolerance_m", "goal_tolerance_rad")
        require_positive(
            self, (*positive, "heuristic_weight", "heuristic_headings"), "SE(2) planner"
        )
        for name in ("uncertain_factor", "heuristic_reach", "lateral_factor"):
            if not getattr(self, name) >= 1:
                raise InputError(f"SE(2) planner setting {name} must be at least 1")
        if not (math.isfinite(self.reverse_penalty) and self.reverse_penalty >= 1):
            raise InputError("SE(2) planner setting reverse_penalty must be at least 1")
        # A negative cost would let the search loop (and its relaxed problem's Dijkstra
        # fail); NaN would make every cost NaN.
        costs = ("turn_penalty", "rotation_cost_m", "change_penalty_m", "clearance_m")
        costs += ("clearance_weight", "analytic_radius_m", "fine_rotate_rad", "departure_m")
        require_non_negative(self, costs, "SE(2) planner")
        counts = ("analytic_every", "max_expansions", "heading_bins")
        for name in counts:
            value = getattr(self, name)
            if isinstance(value, bool) or not (isinstance(value, int) and value >= 1):
                raise InputError(
                    f"SE(2) planner setting {name} must be a positive integer, got {value}"
                )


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
        modes: `(K,)` the arm mode at each pose (`arm_modes.CARRIED` throughout without
            arm modes).
        reconfigurations: the arm motions along the path, in order.
    """

    outcome: str
    poses: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    direction: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    cost: float = math.inf
    expansions: int = 0
    planning_s: float = 0.0
    modes: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    reconfigurations: tuple[Reconfiguration, ...] = ()

    @property
    def found(self) -> bool:
        return self.outcome == "found"

    def legs(self) -> list[slice]:
        """The path's poses driven with one arm configuration each, split at the
        reconfigurations (one slice without): a leg ends at a motion's pose, and the next
        starts at the same base pose."""
        bounds = [0, *[rc.index + 1 for rc in self.reconfigurations], len(self.poses)]
        return [slice(a, b) for a, b in itertools.pairwise(bounds)]

    @property
    def cusps(self) -> int:
        """Changes between forward and reverse travel along the path."""
        moving = self.direction[self.direction != ROTATE]
        return int(np.count_nonzero(moving[1:] != moving[:-1]))


class HybridAStar:
    """The SE(2) search for one arm configuration (one collision checker).

    Args:
        checker: the conservative pose check (and its pose table).
        config: search settings.
        modes: arm modes the search may switch between (their carried checker is `checker`);
            None: the arm keeps its configuration.
        tables: where the relaxed problems of checkers it holds are kept between searches
            (`planning.search_tables`); None: built for this search.
    """

    def __init__(
        self,
        checker: FootprintCollisionChecker | AllOfCheckers,
        config: HybridAStarConfig | None = None,
        modes: ArmModes | None = None,
        tables: SearchTables | None = None,
    ):
        if modes is not None and modes.checkers[0] is not checker:
            raise InputError("the arm modes' carried checker must be the search's checker")
        self.checker = checker
        self.modes = modes
        self.tables = tables
        self.checkers = [checker] if modes is None else list(modes.checkers)
        self.config = config or HybridAStarConfig()
        c, cc = self.config, checker.config
        self.primitives = diff_drive_primitives(
            c.step_m,
            c.turn_rad,
            (c.rotate_rad, c.fine_rotate_rad) if c.fine_rotate_rad > 0 else c.rotate_rad,
            cc.step_m,
            cc.step_rad,
            c.reverse,
        )
        self._headings = c.heading_bins
        self._relative = np.vstack([p.samples for p in self.primitives])
        self._counts = np.array([len(p.samples) for p in self.primitives])
        self._motion_of = np.repeat(np.arange(len(self.primitives)), self._counts)
        self._starts = np.concatenate([[0], np.cumsum(self._counts)[:-1]])
        self._directions = [np.full(len(p.samples), p.direction) for p in self.primitives]
        for directions in self._directions:
            directions.flags.writeable = False  # shared by every node a primitive reaches
        self._grid = _TableGrid.of(checker, self._headings)
        # Built at the first plan, then reused, per mode: the relaxed problem, and the cells
        # where some heading may be clear (the 2D estimate's).
        self._relaxed: list[RelaxedCostToGo] = []
        self._some_heading: list[np.ndarray] = []
        self._in_use = len(self.checkers)  # the arm modes the current search may use
        self._fields: dict[int, tuple] = {}  # per mode, the current goal's estimates

    # ------------------------------------------------------------------ helpers
    def _cell(self, pose) -> tuple[int, int]:
        """(row, col) of the table cell (and of the heuristic's field) holding `pose`."""
        g = self._grid
        return round((pose[1] - g.y0) / g.resolution), round((pose[0] - g.x0) / g.resolution)

    def _bin(self, pose) -> tuple[int, int, int]:
        """The search's bin of `pose`: a map cell and a heading bin (a finer table does not
        make the bins finer)."""
        g = self._grid
        k = round((wrap_angle(float(pose[2])) + math.pi) / g.bin_rad)
        row = math.floor((pose[1] - g.y0 + g.resolution / 2) / g.bin_m)
        col = math.floor((pose[0] - g.x0 + g.resolution / 2) / g.bin_m)
        return row, col, k % self._headings

    def _shortfall(self, table_distance: np.ndarray) -> np.ndarray:
        """Metres each tabulated distance lies below `clearance_m` (0 to `clearance_m`)."""
        c = self.config
        return np.clip(c.clearance_m - table_distance, 0.0, c.clearance_m)

    def _clearance_cost(self, mean_shortfall: float, length: float) -> float:
        """Cost (metres) of driving `length` (rotations count as 5 cm) at this mean shortfall."""
        return self.config.clearance_weight * float(mean_shortfall) * max(length, 0.05)

    def _nodes_of(self, pose) -> tuple[int, int] | None:
        """The relaxed problem's node and the 2D cell index holding `pose`, None off the table."""
        row, col = self._cell(pose)
        g = self._grid
        a, h, w = g.headings, g.rows, g.cols
        if not (0 <= row < h and 0 <= col < w):
            return None
        k = round((wrap_angle(float(pose[2])) + math.pi) / g.heading_rad)
        group = (k % a) * self.config.heuristic_headings // a  # as RelaxedCostToGo.node
        return (group * h + row) * w + col, row * w + col

    def _switches(self, mode: int, other: int) -> float:
        """Least cost of the switches from `mode` to driving in `other`, then carried."""
        if self._in_use == 1:
            return 0.0
        if mode == CARRIED:
            count = 0 if other == CARRIED else 2
        else:
            count = 1 if other in (CARRIED, mode) else 2
        return count * self._least_switch

    def _placed(self, pose, goal) -> tuple[tuple[int, int] | None, float]:
        """What the estimates of `pose` need: its nodes (`_nodes_of`) and its straight-line
        estimate (within the goal tolerance of its position: the turn in place still
        needed)."""
        dist = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        if dist < self.config.goal_tolerance_m:
            turn = abs(float(wrap_angle(goal[2] - pose[2])))
            euclid = self.config.rotation_cost_m * max(0.0, turn - self.config.goal_tolerance_rad)
        else:
            euclid = dist
        return self._nodes_of(pose), euclid

    def _mode_values(self, placed, per_mode) -> list[float]:
        """The unweighted estimate in each mode of a pose `placed` there (`_placed`) from one
        queue's `per_mode` fields (each `(field, which index, reach)`): the field's value (or
        its reach beyond it), at least the straight-line estimate."""
        where, euclid = placed
        out = []
        for values, which, reach in per_mode:
            value = math.inf if where is None else values[where[which]]
            out.append(max(reach if value == math.inf else float(value), euclid))
        return out

    def _heuristics(self, pose, mode, goal, estimates) -> list[float]:
        """The pose's weighted estimate in `mode` of each queue of `estimates` (per queue,
        per mode `(field, which index, reach)`)."""
        weight = self.config.heuristic_weight
        placed = self._placed(pose, goal)
        out = []
        for per_mode in estimates:
            values = self._mode_values(placed, per_mode)
            out.append(
                min(weight * v + self._switches(mode, other) for other, v in enumerate(values))
            )
        return out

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
    def _estimates(self, start_at, goal_at, start, goal) -> list[list[tuple]] | None:
        """Per queue, per mode, `(field, which node index, reach)`; None where no mode's
        relaxation connects the start to the goal (no path)."""
        c = self.config
        setting = (
            c.heuristic_headings,
            c.rotation_cost_m,
            c.uncertain_factor,
            c.clearance_m,
            c.clearance_weight,
            c.lateral_factor,
        )
        while len(self._relaxed) < self._in_use:
            checker = self.checkers[len(self._relaxed)]

            def build(checker=checker) -> tuple[RelaxedCostToGo, np.ndarray]:
                possible, likely = checker.pose_masks()
                problem = RelaxedCostToGo(
                    possible,
                    likely,
                    checker.table_distances(),
                    checker.table.resolution,
                    *setting,
                )
                return problem, possible.any(axis=0)

            problem, some_heading = (
                build() if self.tables is None else self.tables.derived(checker, setting, build)
            )
            self._relaxed.append(problem)
            self._some_heading.append(some_heading)
        relaxed, flat = [], []
        for mode, problem in enumerate(self._relaxed[: self._in_use]):
            if mode not in self._fields:
                reach = c.heuristic_reach * math.hypot(*(goal[:2] - start[:2])) + 2.0
                values = problem.field(goal_at[0], reach).ravel()
                if not np.isfinite(values[start_at[0]]):
                    reach = math.inf
                    values = problem.field(goal_at[0]).ravel()
                some_heading = self._some_heading[mode].copy()
                some_heading.flat[goal_at[1]] = True
                field2d = cost_to_go_2d(some_heading, goal_at[1], self.checker.table.resolution)
                self._fields[mode] = ((values, 0, reach), (field2d.ravel(), 1, math.inf))
            relaxed.append(self._fields[mode][0])
            flat.append(self._fields[mode][1])
        if not any(np.isfinite(values[start_at[0]]) for values, _, _ in relaxed):
            return None
        return [relaxed, flat]

    def plan(self, start, goal, budget_s: float | None = None, start_arm=None) -> SE2Path:
        """A path from `start (3,)` to `goal (3,)` (world `x, y` metres, `theta` radians).

        `budget_s`: wall-clock seconds after which the search gives up (outcome `budget`);
        None: only `max_expansions` bounds it, so the result does not depend on how busy the
        machine is.
        `start_arm`: with arm modes, the arm's configuration `(6,)` at the start (default the
        carried one); the path ends carried.
        """
        began = time.perf_counter()
        start = np.asarray(start, dtype=float)
        goal = np.asarray(goal, dtype=float)
        if start.shape != (3,) or goal.shape != (3,) or not np.all(np.isfinite([*start, *goal])):
            raise InputError("start and goal must be three finite numbers x, y, theta")
        start_mode, arm = CARRIED, None
        if self.modes is not None:
            arm = self.modes.configurations[CARRIED] if start_arm is None else start_arm
            arm = np.asarray(arm, dtype=float)
            start_mode = self.modes.mode_of(arm)
            self._least_switch = self.modes.least_cost()
            self.modes.planned_motions = 0

        def result(outcome, **kw):
            return SE2Path(outcome, planning_s=time.perf_counter() - began, **kw)

        if not self.checkers[start_mode].valid(start[None])[0]:
            return result("start_in_collision")
        if not self.checker.valid(goal[None])[0]:
            return result("goal_in_collision")
        goal_at, start_at = self._nodes_of(goal), self._nodes_of(start)
        if goal_at is None or start_at is None:
            return result("no_path")
        self._fields = {}
        spent, first = 0, None
        if self.modes is not None and start_mode == CARRIED:
            # The carried pose alone first: where it finds a way, the arm is not moved.
            stow = self.modes.config
            if budget_s is None:
                share = (None, min(stow.carried_first_expansions, self.config.max_expansions // 2))
            else:
                share = (min(stow.carried_first_s, budget_s / 2), self.config.max_expansions)
            if min(v for v in share if v is not None) > 0:
                self._in_use = 1
                path, first = self._search(
                    start, goal, start_at, goal_at, CARRIED, arm, began, *share
                )
                if path.found:
                    return path
                spent = path.expansions
        self._in_use = len(self.checkers)
        limit = self.config.max_expansions - (spent if budget_s is None else 0)
        kept = None
        if self.modes is not None and start_mode == CARRIED:
            # What is kept for stowing throughout, should the search with switches run out.
            stow = self.modes.config
            if budget_s is None:
                kept = (None, min(stow.throughout_expansions, limit // 3))
                limit -= kept[1]
            else:
                kept = (min(stow.throughout_s, budget_s / 3), None)
        mixed_s = budget_s if kept is None or budget_s is None else budget_s - kept[0]
        path, _ = self._search(
            start, goal, start_at, goal_at, start_mode, arm, began, mixed_s, limit
        )
        path.expansions += spent
        if path.outcome == "budget" and kept is not None:
            left_s = None if budget_s is None else budget_s - (time.perf_counter() - began)
            throughout = self._stowed_throughout(start, goal, arm, left_s, kept[1])
            if throughout is not None:
                throughout.expansions += path.expansions
                throughout.planning_s = time.perf_counter() - began
                path = throughout
        if path.found and path.reconfigurations and first is not None:
            carried = self._carried_after_all(
                start, goal, start_at, goal_at, arm, began, budget_s, first, path.expansions
            )
            if carried is not None and carried.found:
                return carried
            if carried is not None:
                path.expansions = carried.expansions
                path.planning_s = carried.planning_s
        return path

    def _carried_after_all(
        self, start, goal, start_at, goal_at, arm, began, budget_s, first, expansions
    ) -> SE2Path | None:
        """The carried-first search gone on with what the search that stows left of the budget
        (`expansions` made in all so far, and `budget_s` seconds from `began`), so that the
        arm is folded only where the carried pose finds no way within the whole budget, less
        what stowing took. Its result counts every expansion of the plan; None where no
        budget is left."""
        left = self.config.max_expansions - expansions
        if left <= 0 or (budget_s is not None and time.perf_counter() - began >= budget_s):
            return None
        paused = first.expansions
        self._in_use = 1
        try:
            path, _ = self._search(
                start,
                goal,
                start_at,
                goal_at,
                CARRIED,
                arm,
                began,
                budget_s,
                first.expansions + left,
                first,
            )
        finally:
            self._in_use = len(self.checkers)
        # The others' expansions; `expansions` holds the carried-first search's as its result
        # gave them, one more than it made (the expansion it was refused).
        path.expansions += expansions - (paused + 1)
        return path

    def _stowed_throughout(self, start, goal, arm, budget_s, max_expansions) -> SE2Path | None:
        """The arm stowed at the start, the path driven stowed, the arm unstowed at the goal;
        None where either arm motion is not clear or the stowed search finds no path within
        `budget_s` seconds or `max_expansions` expansions (whichever is not None)."""
        modes = self.modes
        down = modes.motion(start, arm, STOWED)
        if down is None or (budget_s is not None and budget_s <= 0):
            return None
        limit = self.config.max_expansions if max_expansions is None else max_expansions
        if limit < 1:
            return None
        search = HybridAStar(
            modes.checkers[STOWED], dataclasses.replace(self.config, max_expansions=limit)
        )
        inner = search.plan(start, goal, budget_s)
        up = modes.motion(inner.poses[-1], down.end, CARRIED) if inner.found else None
        if up is None:
            return None
        k = len(inner.poses)
        return SE2Path(
            "found",
            poses=np.vstack([start[None], inner.poses, inner.poses[-1:]]),
            direction=np.r_[0, inner.direction, 0].astype(np.int64),
            cost=inner.cost * modes.config.stowed_factor + modes.cost(down) + modes.cost(up),
            expansions=inner.expansions,
            modes=np.r_[CARRIED, np.full(k, STOWED), CARRIED].astype(np.int64),
            reconfigurations=(
                Reconfiguration(0, start.copy(), CARRIED, STOWED, down),
                Reconfiguration(k, inner.poses[-1].copy(), STOWED, CARRIED, up),
            ),
        )

    def _search(
        self,
        start,
        goal,
        start_at,
        goal_at,
        start_mode,
        arm,
        began,
        budget_s,
        max_expansions,
        frontier: _Frontier | None = None,
    ) -> tuple[SE2Path, _Frontier | None]:
        """The search over the first `self._in_use` arm modes (see `plan`), until
        `max_expansions` expansions in all and `budget_s` seconds from `began` (None: no time
        limit). `frontier`: a search this one goes on with (the same modes and goal), as it
        was when it ran out of budget. Returns the result, and where that is `budget` the
        frontier to go on from (None otherwise)."""
        c = self.config

        def result(outcome, **kw):
            return SE2Path(outcome, planning_s=time.perf_counter() - began, **kw)

        if frontier is None:
            estimates = self._estimates(start_at, goal_at, start, goal)
            if estimates is None:
                return result("no_path"), None
            frontier = _Frontier(estimates, _Nodes(start, start_mode, arm))
            # Nodes whose motions are checked finely (`departure_m`), as the start may be.
            if c.departure_m > 0 and not self.checkers[start_mode].valid(start[None], True)[0]:
                frontier.departing.add(0)
            # One queue per estimate, popped in turn, sharing the tree and the visited set (a
            # multi-heuristic search): where one estimate misleads, the other keeps the search
            # going. The start first in each queue (popped at once; the second pop finds it
            # closed).
            frontier.heaps = [[(0.0, 0.0, 0)] for _ in estimates]
        f = frontier
        estimates, nodes, departing, closed, heaps = (
            f.estimates,
            f.nodes,
            f.departing,
            f.closed,
            f.heaps,
        )
        while any(heaps):
            heap = heaps[f.turn % len(heaps)]
            f.turn += 1
            if not heap:
                continue
            popped = heapq.heappop(heap)
            node = popped[2]
            g_node = nodes.costs[node]  # raised where a switch's motion took longer
            pose, mode = nodes.poses[node], nodes.modes[node]
            key = (*self._bin(pose.tolist()), mode)
            if key in closed:
                continue
            pending = nodes.pending[node]
            parent = nodes.parents[node]
            if parent in departing and not nodes.switch_pending[node]:
                checker = self.checkers[mode]
                if not checker.confirm_departure(nodes.poses[parent], nodes.samples[node]):
                    continue
                if (
                    math.hypot(pose[0] - start[0], pose[1] - start[1]) <= c.departure_m
                    and not checker.valid(pose[None], True)[0]
                ):
                    departing.add(node)
            # Lazy: the exact part of a motion's check runs only for motions the search pops.
            elif len(pending) and not self.checkers[mode].confirm(pending):
                continue
            if nodes.switch_pending[node]:
                extra = self._confirm_switch(node, nodes)
                if extra is None:
                    continue
                if extra > 1e-9:
                    # The motion takes longer than the straight one the node was queued with.
                    nodes.costs[node] = g_node + extra
                    for heap_k, h in zip(
                        heaps, self._heuristics(pose, mode, goal, estimates), strict=True
                    ):
                        heapq.heappush(heap_k, (g_node + extra + h, g_node + extra, node))
                    continue
            if f.expansions >= max_expansions or (
                budget_s is not None and time.perf_counter() - began > budget_s
            ):
                # Put the node back where it was, so that a search going on from here makes
                # the expansions an uninterrupted one would.
                heapq.heappush(heap, popped)
                f.turn -= 1
                return result("budget", expansions=f.expansions + 1), f
            closed.add(key)
            f.expansions += 1
            near = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
            if mode == CARRIED:
                if near <= c.goal_tolerance_m and (
                    abs(float(wrap_angle(goal[2] - pose[2]))) <= c.goal_tolerance_rad
                ):
                    return self._path(node, nodes, g_node, f.expansions, began), None
                if f.expansions % c.analytic_every == 0 or near <= c.analytic_radius_m:
                    shot = self._analytic(pose, goal)
                    if shot is not None:
                        samples, dirs, cost = shot
                        last = nodes.add(
                            node, samples, dirs, int(dirs[-1]), np.empty((0, 3)), mode, 0.0
                        )
                        return self._path(last, nodes, g_node + cost, f.expansions, began), None
            self._expand(node, pose, mode, g_node, goal, estimates, closed, heaps, nodes)
        return result("no_path", expansions=f.expansions), None

    def _confirm_switch(self, node, nodes) -> float | None:
        """Plan the arm motion of a switch node the search popped: None where the pose is not
        clear in the new mode or no motion is; else the cost beyond the one it was queued
        with."""
        nodes.switch_pending[node] = False
        pose, mode = nodes.poses[node], nodes.modes[node]
        if not self.checkers[mode].valid(pose[None])[0]:
            return None
        parent = nodes.parents[node]
        motion = self.modes.motion(pose, nodes.arm[parent], mode)
        if motion is None:
            return None
        nodes.motions[node] = motion
        nodes.arm[node] = motion.end
        return self.modes.cost(motion) - self._least_switch

    def _expand(self, node, pose, mode, g_node, goal, estimates, closed, heaps, nodes) -> None:
        c = self.config
        checker = self.checkers[mode]
        arriving = nodes.arriving[node]
        world = _compose(pose, self._relative)
        refused, settled, distance = checker.screen(world, self._motion_of)
        shortfall = np.add.reduceat(self._shortfall(distance), self._starts)
        clearance = (shortfall / self._counts).tolist()
        # Motions the table settles at every pose leave nothing for `confirm`.
        all_settled = np.logical_and.reduceat(settled, self._starts).tolist()
        factor_mode = 1.0 if mode == CARRIED else self.modes.config.stowed_factor
        # Python floats: the per-child binning and estimates below cost less on them than on
        # NumPy scalars, with the same arithmetic.
        ends = world[self._starts + self._counts - 1].tolist()
        goal = goal.tolist()
        offset = 0
        for k, (prim, bad) in enumerate(zip(self.primitives, refused.tolist(), strict=True)):
            n = len(prim.samples)
            rows = slice(offset, offset + n)
            offset += n
            if bad:
                continue
            end = ends[k]
            if (*self._bin(end), mode) in closed:
                continue
            if prim.direction == ROTATE:
                step = c.rotation_cost_m * abs(prim.turn_rad)
            else:
                factor = 1.0 if prim.direction == FORWARD else c.reverse_penalty
                step = prim.length_m * factor + c.turn_penalty * abs(prim.turn_rad)
                if arriving != ROTATE and arriving != prim.direction:
                    step += c.change_penalty_m
            step += self._clearance_cost(clearance[k], prim.length_m)
            h = self._heuristics(end, mode, goal, estimates)
            if math.inf in h:
                continue  # a relaxation has no path from there
            cost = g_node + step * factor_mode
            heading = prim.direction if prim.direction != ROTATE else arriving
            samples = world[rows]
            child = nodes.add(
                node,
                samples,
                self._directions[k],
                heading,
                _SETTLED if all_settled[k] else samples[~settled[rows]],
                mode,
                cost,
            )
            for heap, estimate in zip(heaps, h, strict=True):
                heapq.heappush(heap, (cost + estimate, cost, child))
        if nodes.motions[node] is not None or self._in_use == 1:
            return  # the arm has just moved here, or the search keeps the carried pose
        # Switch only where the relaxed estimate says it pays: stow where the stowed way on,
        # with both switches, looks cheaper than the carried one; take the carried pose back
        # wherever it has a way on.
        values = self._mode_values(self._placed(pose, goal), estimates[0])
        weight = self.config.heuristic_weight
        for other in range(self._in_use):
            if other == mode or (*self._bin(pose), other) in closed:
                continue
            if other != CARRIED and not (
                weight * values[other] + 2 * self._least_switch < weight * values[CARRIED]
            ):
                continue
            if other == CARRIED and not math.isfinite(values[CARRIED]):
                continue
            h = self._heuristics(pose, other, goal, estimates)
            if math.inf in h:
                continue
            cost = g_node + self._least_switch
            child = nodes.add(
                node, pose[None], np.zeros(1, np.int64), arriving, np.empty((0, 3)), other, cost
            )
            nodes.switch_pending[child] = True
            for heap, estimate in zip(heaps, h, strict=True):
                heapq.heappush(heap, (cost + estimate, cost, child))

    def _path(self, node, nodes, cost, expansions, began) -> SE2Path:
        chain = []
        while node != -1:
            chain.append(node)
            node = nodes.parents[node]
        chain.reverse()
        reconfigurations, index = [], 0
        for k in chain:
            if nodes.motions[k] is not None:
                parent = nodes.parents[k]
                reconfigurations.append(
                    Reconfiguration(
                        index - 1,
                        nodes.poses[k].copy(),
                        nodes.modes[parent],
                        nodes.modes[k],
                        nodes.motions[k],
                    )
                )
            index += len(nodes.samples[k])
        return SE2Path(
            "found",
            poses=np.vstack([nodes.samples[k] for k in chain]),
            direction=np.concatenate([nodes.directions[k] for k in chain]).astype(np.int64),
            cost=float(cost),
            expansions=expansions,
            planning_s=time.perf_counter() - began,
            modes=np.concatenate(
                [np.full(len(nodes.samples[k]), nodes.modes[k]) for k in chain]
            ).astype(np.int64),
            reconfigurations=tuple(reconfigurations),
        )


@dataclass(frozen=True)
class _TableGrid:
    """The pose table's cells and headings and the search's bins, as plain numbers: the
    search bins and places every pose it makes, and reads them here rather than through
    the checker's table and settings.

    Attributes:
        x0, y0: world metres of the table's first cell centre.
        resolution: metres per table cell.
        bin_m: metres per side of a search bin (the map's cell, however fine the table).
        bin_rad: radians per search heading bin.
        heading_rad: radians per table heading.
        headings, rows, cols: the table's shape `(A, H, W)`.
    """

    x0: float
    y0: float
    resolution: float
    bin_m: float
    bin_rad: float
    heading_rad: float
    headings: int
    rows: int
    cols: int

    @classmethod
    def of(cls, checker, heading_bins: int) -> _TableGrid:
        t = checker.table
        a, h, w = t.distance.shape
        r = t.resolution
        return cls(
            t.x0,
            t.y0,
            r,
            r * checker.config.refine,
            2 * math.pi / heading_bins,
            2 * math.pi / a,
            a,
            h,
            w,
        )


@dataclass
class _Frontier:
    """A search as it stood when it ran out of budget, to go on from: its estimates, tree,
    visited set and queues, and the expansions and pops made."""

    estimates: list
    nodes: _Nodes
    departing: set = field(default_factory=set)
    closed: set = field(default_factory=set)
    heaps: list = field(default_factory=list)
    expansions: int = 0
    turn: int = 0


class _Nodes:
    """The search tree: per node its parent, the motion that reached it, and what of that
    motion's check is still to be done when it is popped; with arm modes also its mode, its
    arm configuration and the arm motion that reached it (None: the base moved)."""

    def __init__(self, start: np.ndarray, mode: int = CARRIED, arm=None):
        self.poses = [start]
        self.parents = [-1]
        self.samples = [start[None]]
        self.directions = [np.zeros(1, np.int64)]
        self.arriving = [ROTATE]
        self.pending = [np.empty((0, 3))]
        self.modes = [mode]
        self.arm = [arm]
        self.motions = [None]
        self.switch_pending = [False]
        self.costs = [0.0]

    def add(self, parent, samples, directions, arriving, pending, mode, cost) -> int:
        self.poses.append(samples[-1])
        self.parents.append(parent)
        self.samples.append(samples)
        self.directions.append(directions)
        self.arriving.append(arriving)
        self.pending.append(pending)
        self.modes.append(mode)
        self.arm.append(self.arm[parent])
        self.motions.append(None)
        self.switch_pending.append(False)
        self.costs.append(cost)
        return len(self.poses) - 1


def _compose(pose, relative: np.ndarray) -> np.ndarray:
    """`(K, 3)` world poses of `relative (K, 3)` poses taken from `pose (3,)`."""
    pose = np.asarray(pose, dtype=float)
    out = np.empty_like(relative)
    out[:, :2] = transform_points(relative[:, :2], pose)
    out[:, 2] = wrap_angle(pose[2] + relative[:, 2])
    return out
