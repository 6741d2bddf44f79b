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
import itertools
import math
import time
from dataclasses import dataclass, field

import numpy as np
from numba.typed import List

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.planning import search_core as core
from npfield_wb.planning.arm_modes import CARRIED, STOWED, ArmModes, Reconfiguration
from npfield_wb.planning.heuristic import RelaxedCostToGo
from npfield_wb.planning.motion_primitives import (
    ROTATE,
    diff_drive_primitives,
)
from npfield_wb.planning.se2_collision import (
    AllOfCheckers,
    Certificates,
    FootprintCollisionChecker,
)
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.se2 import wrap_angle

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
        limit: with the outcome `budget`, which limit ended the search: `expansions`
            (`max_expansions`) or `time` (the wall-clock budget); None otherwise.
    """

    outcome: str
    poses: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    direction: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    cost: float = math.inf
    expansions: int = 0
    planning_s: float = 0.0
    modes: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    reconfigurations: tuple[Reconfiguration, ...] = ()
    limit: str | None = None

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
        self._prims = (
            np.ascontiguousarray(np.vstack([p.samples for p in self.primitives])),
            np.concatenate([[0], np.cumsum([len(p.samples) for p in self.primitives])[:-1]]),
            np.array([len(p.samples) for p in self.primitives], np.int64),
            np.array([p.direction for p in self.primitives], np.int64),
            np.array([p.length_m for p in self.primitives]),
            np.array([p.turn_rad for p in self.primitives]),
        )
        self._members = [
            member
            for mode_checker in self.checkers
            for member in (
                mode_checker.checkers if isinstance(mode_checker, AllOfCheckers) else [mode_checker]
            )
        ]
        self._tabs = _tables(self.checkers, self._members)
        self._par, self._ipar = _parameters(self.config, self._members, self.checkers)
        # Built at the first plan, then reused, per mode: the relaxed problem (with the
        # cells where some heading may be clear, the 2D estimate's).
        self._relaxed: list[RelaxedCostToGo] = []
        self._in_use = len(self.checkers)  # the arm modes the current search may use
        self._fields: dict[int, tuple] = {}  # per mode, the current goal's estimates

    def _nodes_of(self, pose) -> tuple[int, int] | None:
        """The relaxed problem's node and the 2D cell index holding `pose`, None off the table."""
        t = self.checker.table
        a, h, w = t.distance.shape
        row = round((pose[1] - t.y0) / t.resolution)
        col = round((pose[0] - t.x0) / t.resolution)
        if not (0 <= row < h and 0 <= col < w):
            return None
        k = round((wrap_angle(float(pose[2])) + math.pi) / (2 * math.pi / a))
        group = (k % a) * self.config.heuristic_headings // a  # as RelaxedCostToGo.node
        return (group * h + row) * w + col, row * w + col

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

            def build(checker=checker) -> RelaxedCostToGo:
                possible, likely = checker.pose_masks()
                return RelaxedCostToGo(
                    possible,
                    likely,
                    checker.table_distances(),
                    checker.table.resolution,
                    *setting,
                )

            self._relaxed.append(
                build() if self.tables is None else self.tables.derived(checker, setting, build)
            )
        relaxed, flat = [], []
        for mode, problem in enumerate(self._relaxed[: self._in_use]):
            if mode not in self._fields:
                reach = c.heuristic_reach * math.hypot(*(goal[:2] - start[:2])) + 2.0
                values = problem.field(goal_at[0], reach).ravel()
                if not np.isfinite(values[start_at[0]]):
                    reach = math.inf
                    values = problem.field(goal_at[0]).ravel()
                field2d = problem.flat_field(goal_at[1])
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
        core.warm_up()  # compiled code is loaded before the clock starts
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
            frontier = _Frontier.new(estimates, start, start_mode, arm, self)
            # Nodes whose motions are checked finely (`departure_m`), as the start may be.
            if c.departure_m > 0 and not self.checkers[start_mode].valid(start[None], True)[0]:
                frontier.tree[6][0] |= core.DEPARTING
        f = frontier
        f.counters[core.C_MAX] = max_expansions
        f.counters[core.C_IN_USE] = self._in_use
        if self.modes is not None:
            self._par[core.P_LEAST_SWITCH] = self._least_switch
            self._par[core.P_STOWED_FACTOR] = self.modes.config.stowed_factor
        stores = [m.certificates for m in self._members]
        for store in stores:
            # Room for about an exact distance every other expansion: what fills it up
            # meanwhile is measured again when needed, not kept.
            store.reserve(4096 + (max_expansions - int(f.counters[core.C_EXPANSIONS])) // 2)
            store.in_use = True
        certs = Certificates.as_members(stores)
        callbacks = _SearchCallbacks(self, f, start, began, budget_s)
        try:
            with core.using(callbacks):
                how, f.tree, f.queues, shot, shot_dirs = core.search(
                    np.asarray(goal, dtype=float),
                    self._prims,
                    self._tabs,
                    certs,
                    f.fields,
                    self._par,
                    self._ipar,
                    f.tree,
                    f.queues,
                    f.closed,
                    f.counters,
                    f.out,
                )
        finally:
            for store in stores:
                store.in_use = False
        expansions = int(f.counters[core.C_EXPANSIONS])
        if how == core.BUDGET:
            limit = "time" if callbacks.late else "expansions"
            return result("budget", expansions=expansions + 1, limit=limit), f
        if how == core.NO_PATH:
            return result("no_path", expansions=expansions), None
        end = int(f.counters[core.C_END])
        tail = (shot, shot_dirs) if how == core.FOUND_ANALYTIC else None
        return self._path(f, end, float(f.out[0]), tail, expansions, began), None

    def _switched(self, f: _Frontier, node: int, pose, mode: int, parents) -> tuple[bool, float]:
        """Plan the arm motion of a switch node the search popped: `(False, 0)` where the pose
        is not clear in the new mode or no motion is; else `(True, the cost beyond the one it
        was queued with)`."""
        if not self.checkers[mode].valid(pose[None])[0]:
            return False, 0.0
        motion = self.modes.motion(pose, f.arm_of(int(parents[node]), parents), mode)
        if motion is None:
            return False, 0.0
        f.motions[node] = motion
        return True, self.modes.cost(motion) - self._least_switch

    def _path(self, f: _Frontier, node: int, cost: float, tail, expansions, began) -> SE2Path:
        """The found path ending at `node` (and, after it, the analytic expansion `tail`:
        its samples and directions)."""
        pose, parent, prim, mode = f.tree[:4]
        chain = []
        while node != -1:
            chain.append(node)
            node = int(parent[node])
        chain.reverse()
        directions = self._prims[3]
        samples, dirs, modes, reconfigurations, index = [], [], [], [], 0
        for k in chain:
            here = core.node_samples(f.tree, k, self._prims)
            if k in f.motions:
                up = int(parent[k])
                reconfigurations.append(
                    Reconfiguration(
                        index - 1, pose[k].copy(), int(mode[up]), int(mode[k]), f.motions[k]
                    )
                )
            samples.append(here)
            dirs.append(np.full(len(here), directions[prim[k]] if prim[k] >= 0 else 0))
            modes.append(np.full(len(here), mode[k]))
            index += len(here)
        if tail is not None:
            samples.append(tail[0])
            dirs.append(tail[1])
            modes.append(np.full(len(tail[1]), CARRIED))
        return SE2Path(
            "found",
            poses=np.vstack(samples),
            direction=np.concatenate(dirs).astype(np.int64),
            cost=float(cost),
            expansions=expansions,
            planning_s=time.perf_counter() - began,
            modes=np.concatenate(modes).astype(np.int64),
            reconfigurations=tuple(reconfigurations),
        )


def _tables(checkers, members) -> tuple:
    """The checkers' tables as the compiled search takes them (`search_core`'s `tabs`)."""
    first, count, at = [], [], 0
    for checker in checkers:
        n = len(checker.checkers) if isinstance(checker, AllOfCheckers) else 1
        first.append(at)
        count.append(n)
        at += n
    geometry = {
        (m.table.x0, m.table.y0, m.table.resolution, m.table.distance.shape) for m in members
    }
    if len(geometry) != 1:
        raise InputError("the SE(2) search's checkers must share one map and its headings")
    return (
        List([np.ascontiguousarray(m.table.distance, dtype=float).ravel() for m in members]),
        List([np.ascontiguousarray(m.inside, dtype=bool).ravel() for m in members]),
        np.array([m.upper_m for m in members]),
        np.array([m.lower_m for m in members]),
        np.array([m.config.margin_m + m.motion_slack_m for m in members]),
        np.array([m.radius_m for m in members]),
        np.array(first, np.int64),
        np.array(count, np.int64),
    )


def _parameters(config: HybridAStarConfig, members, checkers) -> tuple[np.ndarray, np.ndarray]:
    """The search's settings and its table's geometry as the compiled search takes them."""
    c, t, cc = config, members[0].table, members[0].config
    a, h, w = t.distance.shape
    par = np.zeros(core.P_SLOTS)
    ipar = np.zeros(core.Q_SLOTS, np.int64)
    store = members[0].certificates
    par[[core.P_X0, core.P_Y0, core.P_RES]] = t.x0, t.y0, t.resolution
    par[core.P_BIN_M] = t.resolution * cc.refine
    par[core.P_BIN_RAD] = 2 * math.pi / c.heading_bins
    par[core.P_HEADING_RAD] = 2 * math.pi / a
    par[core.P_CLEARANCE_M], par[core.P_CLEARANCE_WEIGHT] = c.clearance_m, c.clearance_weight
    par[core.P_ROTATION_COST], par[core.P_REVERSE_PENALTY] = c.rotation_cost_m, c.reverse_penalty
    par[core.P_TURN_PENALTY], par[core.P_CHANGE_PENALTY] = c.turn_penalty, c.change_penalty_m
    par[core.P_GOAL_TOL_M], par[core.P_GOAL_TOL_RAD] = c.goal_tolerance_m, c.goal_tolerance_rad
    par[core.P_ANALYTIC_RADIUS], par[core.P_WEIGHT] = c.analytic_radius_m, c.heuristic_weight
    par[core.P_CHECK_M], par[core.P_CHECK_RAD] = cc.step_m, cc.step_rad
    par[core.P_BUCKET_M] = store.par[core.P_BUCKET_M]
    par[core.P_DEPARTURE_M] = c.departure_m
    ipar[[core.Q_A, core.Q_H, core.Q_W]] = a, h, w
    ipar[core.Q_BINS] = c.heading_bins
    ipar[core.Q_BIN_ROWS] = h // cc.refine + 2
    ipar[core.Q_BIN_COLS] = w // cc.refine + 2
    ipar[core.Q_GROUPS] = c.heuristic_headings
    ipar[core.Q_ANALYTIC_EVERY] = c.analytic_every
    ipar[core.Q_REVERSE] = int(c.reverse)
    for slot in (core.Q_SECTORS, core.Q_BUCKET_ROWS, core.Q_BUCKET_COLS):
        ipar[slot] = store.ipar[slot]
    return par, ipar


class _SearchCallbacks(core.Callbacks):
    """What the compiled search asks of this search (`search_core.Callbacks`)."""

    def __init__(self, search: HybridAStar, frontier, start, began, budget_s):
        self.search, self.frontier, self.start = search, frontier, start
        self.began, self.budget_s = began, budget_s
        self.late = False  # the clock ended the search

    def exact(self, member, x, y, theta):
        checker = self.search._members[member]
        checker.exact_calls += 1
        return float(checker.measure(x, y, theta))

    def departure(self, parent_pose, samples, pose, mode):
        checker = self.search.checkers[mode]
        if not checker.confirm_departure(parent_pose, samples):
            return 0
        near = math.hypot(pose[0] - self.start[0], pose[1] - self.start[1])
        if near <= self.search.config.departure_m and not checker.valid(pose[None], True)[0]:
            return 2
        return 1

    def switch(self, node, pose, mode, parents, flags):
        return self.search._switched(self.frontier, node, pose, mode, parents)

    def out_of_time(self):
        if self.budget_s is not None and time.perf_counter() - self.began > self.budget_s:
            self.late = True
        return self.late


@dataclass
class _Frontier:
    """A search's state, kept to go on from when it ran out of budget: its estimates (the
    compiled search's `fields`), tree, queues, visited set and counters, and the arm motions
    of the switches it made (node -> `ArmMotion`) with the arm it started with."""

    fields: tuple
    tree: tuple
    queues: tuple
    closed: np.ndarray
    counters: np.ndarray
    out: np.ndarray
    start_arm: np.ndarray | None
    motions: dict = field(default_factory=dict)

    @classmethod
    def new(cls, estimates, start, mode: int, arm, search: HybridAStar) -> _Frontier:
        relaxed, flat = estimates
        fields = (
            List([_read_only(values) for values, _, _ in relaxed]),
            np.array([reach for _, _, reach in relaxed], dtype=float),
            List([_read_only(values) for values, _, _ in flat]),
        )
        cap = 1024
        tree = (
            np.empty((cap, 3)),
            np.empty(cap, np.int64),
            np.empty(cap, np.int64),
            np.empty(cap, np.int64),
            np.empty(cap, np.int64),
            np.empty(cap),
            np.zeros(cap, np.int64),
        )
        tree[0][0] = start
        tree[1][0], tree[2][0], tree[3][0], tree[4][0], tree[5][0] = -1, core.START, mode, 0, 0.0
        queues = (np.zeros((2, cap)), np.zeros((2, cap)), np.zeros((2, cap), np.int64))
        queues = (*queues, np.ones(2, np.int64))  # the start first in each queue
        counters = np.zeros(core.C_SLOTS, np.int64)
        counters[core.C_NODES] = 1
        ipar = search._ipar
        bins = ipar[core.Q_BIN_ROWS] * ipar[core.Q_BIN_COLS] * ipar[core.Q_BINS]
        closed = np.zeros(len(search.checkers) * int(bins), np.uint8)
        return cls(fields, tree, queues, closed, counters, np.zeros(1), arm)

    @property
    def expansions(self) -> int:
        return int(self.counters[core.C_EXPANSIONS])

    def arm_of(self, node: int, parents) -> np.ndarray | None:
        """The arm configuration at `node`: that of the last switch on its way from the start."""
        while node > 0 and node not in self.motions:
            node = int(parents[node])
        return self.motions[node].end if node in self.motions else self.start_arm


def _read_only(values: np.ndarray) -> np.ndarray:
    """`values` as a read-only contiguous float64 view (the fields are kept between plans;
    one array type for the compiled search)."""
    out = np.ascontiguousarray(values, dtype=float).view()
    out.flags.writeable = False
    return out
