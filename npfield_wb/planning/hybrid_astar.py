"""Hybrid-A* over SE(2) for a differential-drive base and the footprint its arm gives it.

Why Hybrid-A* rather than a state lattice: the footprint changes with the arm, so precomputed
lattice primitives would still need their swept cells re-checked for every arm configuration,
while Hybrid-A* keeps continuous poses (no snapping error in the path itself), needs only
short primitives, and reaches the goal exactly through analytic expansions. Its bins (cell and
heading) only decide which poses count as already visited, as in Nav2's Smac Hybrid-A*.

The search (one concept per module, as nav2_smac_planner keeps them): the collision checker is
`planning.se2_collision`, the motions are `planning.motion_primitives`, the estimates'
fields `planning.heuristic`; the search itself runs compiled (`planning.search_core` and the
modules it names), and this module holds the plan around it: the fields, the search over
the arm modes in use, and the path made of what the core found.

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
not gain by switching early). The goal is reached only in the carried mode. The order of a
plan's searches with arm modes (carried first, with switches, stowed throughout, carried again)
is `planning.arm_mode_plan`.

The result lists poses with headings and the direction of travel of the motion that reached
each pose, so cusps and rotations in place are explicit, and with arm modes the mode of each
pose and the reconfigurations.
"""

from __future__ import annotations

import math
import time

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.planning import compiled_geometry as geo
from npfield_wb.planning import search_core as core
from npfield_wb.planning.arm_mode_plan import plan_in_modes
from npfield_wb.planning.arm_modes import CARRIED, ArmModes, Reconfiguration
from npfield_wb.planning.certificates import Certificates
from npfield_wb.planning.compiled_callbacks import using
from npfield_wb.planning.heuristic import RelaxedCostToGo
from npfield_wb.planning.motion_primitives import (
    diff_drive_primitives,
)
from npfield_wb.planning.se2_collision import AllOfCheckers, FootprintCollisionChecker
from npfield_wb.planning.se2_path import SE2Path
from npfield_wb.planning.search_config import HybridAStarConfig
from npfield_wb.planning.search_state import (
    Frontier,
    SearchCallbacks,
    compiled_parameters,
    compiled_tables,
)
from npfield_wb.planning.search_tables import SearchTables
from npfield_wb.se2 import wrap_angle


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
        self._tabs, self._members = compiled_tables(self.checkers)
        self._par, self._ipar = compiled_parameters(self.config, self._members)
        # Built at the first plan, then reused, per mode: the relaxed problem (with the
        # cells where some heading may be clear, the 2D estimate's).
        self._relaxed: list[RelaxedCostToGo] = []
        self.in_use = len(self.checkers)  # the arm modes the current search may use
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
    def _estimates(self, start_at, goal_at, start, goal) -> list[tuple] | None:
        """Per mode in use, `(relaxed field, its reach, 2D field)` (flat arrays, metres);
        None where no mode's relaxation connects the start to the goal (no path)."""
        c = self.config
        setting = (
            c.heuristic_headings,
            c.rotation_cost_m,
            c.uncertain_factor,
            c.clearance_m,
            c.clearance_weight,
            c.lateral_factor,
        )
        while len(self._relaxed) < self.in_use:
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
        for mode, problem in enumerate(self._relaxed[: self.in_use]):
            if mode not in self._fields:
                reach = c.heuristic_reach * math.hypot(*(goal[:2] - start[:2])) + 2.0
                values = problem.field(goal_at[0], reach).ravel()
                if not np.isfinite(values[start_at[0]]):
                    reach = math.inf
                    values = problem.field(goal_at[0]).ravel()
                self._fields[mode] = (values, reach, problem.flat_field(goal_at[1]).ravel())
        per_mode = [self._fields[mode] for mode in range(self.in_use)]
        if not any(np.isfinite(values[start_at[0]]) for values, _, _ in per_mode):
            return None
        return per_mode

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
        return plan_in_modes(self, start, goal, start_at, goal_at, start_mode, arm, began, budget_s)

    def search_modes(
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
        frontier: Frontier | None = None,
    ) -> tuple[SE2Path, Frontier | None]:
        """The search over the first `self.in_use` arm modes (see `plan`), until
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
            frontier = Frontier.new(estimates, start, start_mode, arm, self)
            # Nodes whose motions are checked finely (`departure_m`), as the start may be.
            if c.departure_m > 0 and not self.checkers[start_mode].valid(start[None], True)[0]:
                frontier.tree[6][0] |= core.DEPARTING
        f = frontier
        f.counters[core.C_MAX] = max_expansions
        f.counters[core.C_IN_USE] = self.in_use
        if self.modes is not None:
            self._par[geo.P_LEAST_SWITCH] = self._least_switch
            self._par[geo.P_STOWED_FACTOR] = self.modes.config.stowed_factor
        stores = [m.certificates for m in self._members]
        for store in stores:
            # Room for about an exact distance every other expansion: what fills it up
            # meanwhile is measured again when needed, not kept.
            store.reserve(4096 + (max_expansions - int(f.counters[core.C_EXPANSIONS])) // 2)
            store.in_use = True
        certs, write_back = Certificates.as_members(stores)
        callbacks = SearchCallbacks(self, f, start, began, budget_s)
        try:
            with using(callbacks):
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
            write_back()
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

    def _switched(self, f: Frontier, node: int, pose, mode: int, parents) -> tuple[bool, float]:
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

    def _path(self, f: Frontier, node: int, cost: float, tail, expansions, began) -> SE2Path:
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
