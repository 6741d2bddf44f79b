"""What the SE(2) search hands its compiled core (`planning.search_core`): the checkers'
tables and the settings as arrays, the state of a search (to go on from when it ran out of
budget), and the callbacks that answer what only Python can."""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.planning import compiled_geometry as geo
from npfield_wb.planning import search_core as core
from npfield_wb.planning.compiled_callbacks import Callbacks
from npfield_wb.planning.se2_collision import AllOfCheckers
from npfield_wb.planning.search_config import HybridAStarConfig


def compiled_tables(checkers) -> tuple[tuple, list]:
    """The tables of the checkers (one per arm mode) as the compiled search takes them
    (`search_core`'s `tabs`), and their members in that order: a mode's own checker, or each
    of an `AllOfCheckers`'."""
    groups = [c.checkers if isinstance(c, AllOfCheckers) else [c] for c in checkers]
    members = [member for group in groups for member in group]
    count = [len(group) for group in groups]
    first = np.cumsum([0, *count[:-1]])
    geometry = {
        (m.table.x0, m.table.y0, m.table.resolution, m.table.distance.shape) for m in members
    }
    if len(geometry) != 1:
        raise InputError("the SE(2) search's checkers must share one map and its headings")
    tabs = (
        rows([np.ascontiguousarray(m.table.distance, dtype=float).ravel() for m in members]),
        rows([np.ascontiguousarray(m.inside, dtype=bool).ravel() for m in members]),
        np.array([m.upper_m for m in members]),
        np.array([m.lower_m for m in members]),
        np.array([m.config.margin_m + m.motion_slack_m for m in members]),
        np.array([m.radius_m for m in members]),
        np.array(first, np.int64),
        np.array(count, np.int64),
    )
    return tabs, members


def compiled_parameters(config: HybridAStarConfig, members) -> tuple[np.ndarray, np.ndarray]:
    """The search's settings and its table's geometry as the compiled search takes them."""
    c, t, cc = config, members[0].table, members[0].config
    a, h, w = t.distance.shape
    par = np.zeros(geo.P_SLOTS)
    ipar = np.zeros(geo.Q_SLOTS, np.int64)
    store = members[0].certificates
    par[[geo.P_X0, geo.P_Y0, geo.P_RES]] = t.x0, t.y0, t.resolution
    par[geo.P_BIN_M] = t.resolution * cc.refine
    par[geo.P_BIN_RAD] = 2 * math.pi / c.heading_bins
    par[geo.P_HEADING_RAD] = 2 * math.pi / a
    par[geo.P_CLEARANCE_M], par[geo.P_CLEARANCE_WEIGHT] = c.clearance_m, c.clearance_weight
    par[geo.P_ROTATION_COST], par[geo.P_REVERSE_PENALTY] = c.rotation_cost_m, c.reverse_penalty
    par[geo.P_TURN_PENALTY], par[geo.P_CHANGE_PENALTY] = c.turn_penalty, c.change_penalty_m
    par[geo.P_GOAL_TOL_M], par[geo.P_GOAL_TOL_RAD] = c.goal_tolerance_m, c.goal_tolerance_rad
    par[geo.P_ANALYTIC_RADIUS], par[geo.P_WEIGHT] = c.analytic_radius_m, c.heuristic_weight
    par[geo.P_CHECK_M], par[geo.P_CHECK_RAD] = cc.step_m, cc.step_rad
    par[geo.P_BUCKET_M] = store.par[geo.P_BUCKET_M]
    ipar[[geo.Q_A, geo.Q_H, geo.Q_W]] = a, h, w
    ipar[geo.Q_BINS] = c.heading_bins
    ipar[geo.Q_BIN_ROWS] = h // cc.refine + 2
    ipar[geo.Q_BIN_COLS] = w // cc.refine + 2
    ipar[geo.Q_GROUPS] = c.heuristic_headings
    ipar[geo.Q_ANALYTIC_EVERY] = c.analytic_every
    ipar[geo.Q_REVERSE] = int(c.reverse)
    for slot in (geo.Q_SECTORS, geo.Q_BUCKET_ROWS, geo.Q_BUCKET_COLS):
        ipar[slot] = store.ipar[slot]
    return par, ipar


class SearchCallbacks(Callbacks):
    """What the compiled search asks of this search (`search_core.Callbacks`)."""

    def __init__(self, search, frontier, start, began, budget_s):
        self.search, self.frontier, self.start = search, frontier, start
        self.began, self.budget_s = began, budget_s
        self.late = False  # the clock ended the search

    def exact(self, member, x, y, theta):
        return self.search._members[member].exact(x, y, theta)

    def departure(self, parent_pose, samples, pose, mode):
        checker = self.search.checkers[mode]
        if not checker.confirm_departure(parent_pose, samples):
            return 0
        near = math.hypot(pose[0] - self.start[0], pose[1] - self.start[1])
        if near <= self.search.config.departure_m and not checker.valid(pose[None], True)[0]:
            return 2
        return 1

    def switch(self, node, pose, mode, parents):
        return self.search._switched(self.frontier, node, pose, mode, parents)

    def out_of_time(self):
        if self.budget_s is not None and time.perf_counter() - self.began > self.budget_s:
            self.late = True
        return self.late


@dataclass
class Frontier:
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
    def new(cls, estimates, start, mode: int, arm, search) -> Frontier:
        """A search from `start` in `mode` with the arm `arm`, over `estimates` (per mode
        `(relaxed field, its reach, 2D field)`)."""
        fields = (
            read_only(rows([relaxed for relaxed, _, _ in estimates])),
            np.array([reach for _, reach, _ in estimates], dtype=float),
            read_only(rows([flat for _, _, flat in estimates])),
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
        bins = ipar[geo.Q_BIN_ROWS] * ipar[geo.Q_BIN_COLS] * ipar[geo.Q_BINS]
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


def read_only(values: np.ndarray) -> np.ndarray:
    """`values` as a read-only contiguous float64 view (the fields are kept between plans;
    one array type for the compiled search)."""
    out = np.ascontiguousarray(values, dtype=float).view()
    out.flags.writeable = False
    return out


def rows(arrays: list[np.ndarray]) -> np.ndarray:
    """Equal-length 1-D arrays as the rows of one 2-D array: a view of the one array where
    there is one (a table is not copied), else stacked."""
    if len(arrays) == 1:
        return arrays[0][None]
    return np.stack(arrays)
