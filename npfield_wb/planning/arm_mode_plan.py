"""The order of the searches of a plan with arm modes (stowing to pass).

A search that starts carried first searches without switches for `StowConfig.carried_first_s`
(or `carried_first_expansions`): where the carried pose finds a way, the plan is the one the
arm would have without stowing. Where the search with switches runs out of budget, the part
kept for it (`StowConfig.throughout_s`) searches with the arm stowed throughout: stowed at the
start, unstowed at the goal. Where either finds a way that stows, the carried search goes on
from where it stopped, with what is left of the budget, and where it now finds a way, that is
the plan (the one an uninterrupted carried search finds): the arm is moved only where the
carried pose finds no way within the whole budget, less what the search that stows took.
Without arm modes a plan is one search.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from npfield_wb.planning.arm_modes import CARRIED, STOWED, Reconfiguration
from npfield_wb.planning.se2_path import SE2Path


def plan_in_modes(
    search, start, goal, start_at, goal_at, start_mode, arm, began, budget_s
) -> SE2Path:
    """The plan of `search` (a `HybridAStar`) from `start (3,)` to `goal (3,)`, their nodes
    `start_at` and `goal_at`, the arm in `start_mode` with configuration `arm` (None without
    arm modes), begun at `began` (`time.perf_counter`) within `budget_s` seconds (None: its
    expansions alone bound it)."""
    spent, first = 0, None
    if search.modes is not None and start_mode == CARRIED:
        # The carried pose alone first: where it finds a way, the arm is not moved.
        stow = search.modes.config
        if budget_s is None:
            share = (None, min(stow.carried_first_expansions, search.config.max_expansions // 2))
        else:
            share = (min(stow.carried_first_s, budget_s / 2), search.config.max_expansions)
        if min(v for v in share if v is not None) > 0:
            search.in_use = 1
            path, first = search.search_modes(
                start, goal, start_at, goal_at, CARRIED, arm, began, *share
            )
            if path.found:
                return path
            spent = path.expansions
    search.in_use = len(search.checkers)
    limit = search.config.max_expansions - (spent if budget_s is None else 0)
    kept = None
    if search.modes is not None and start_mode == CARRIED:
        # What is kept for stowing throughout, should the search with switches run out.
        stow = search.modes.config
        if budget_s is None:
            kept = (None, min(stow.throughout_expansions, limit // 3))
            limit -= kept[1]
        else:
            kept = (min(stow.throughout_s, budget_s / 3), None)
    mixed_s = budget_s if kept is None or budget_s is None else budget_s - kept[0]
    path, _ = search.search_modes(
        start, goal, start_at, goal_at, start_mode, arm, began, mixed_s, limit
    )
    path.expansions += spent
    if path.outcome == "budget" and kept is not None:
        left_s = None if budget_s is None else budget_s - (time.perf_counter() - began)
        throughout = _stowed_throughout(search, start, goal, arm, left_s, kept[1])
        if throughout is not None:
            throughout.expansions += path.expansions
            throughout.planning_s = time.perf_counter() - began
            path = throughout
    if path.found and path.reconfigurations and first is not None:
        carried = _carried_after_all(
            search, start, goal, start_at, goal_at, arm, began, budget_s, first, path.expansions
        )
        if carried is not None and carried.found:
            return carried
        if carried is not None:
            path.expansions = carried.expansions
            path.planning_s = carried.planning_s
    return path


def _carried_after_all(
    search, start, goal, start_at, goal_at, arm, began, budget_s, first, expansions
) -> SE2Path | None:
    """The carried-first search gone on with what the search that stows left of the budget
    (`expansions` made in all so far, and `budget_s` seconds from `began`), so that the
    arm is folded only where the carried pose finds no way within the whole budget, less
    what stowing took. Its result counts every expansion of the plan; None where no
    budget is left."""
    left = search.config.max_expansions - expansions
    if left <= 0 or (budget_s is not None and time.perf_counter() - began >= budget_s):
        return None
    paused = first.expansions
    search.in_use = 1
    try:
        path, _ = search.search_modes(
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
        search.in_use = len(search.checkers)
    # The others' expansions; `expansions` holds the carried-first search's as its result
    # gave them, one more than it made (the expansion it was refused).
    path.expansions += expansions - (paused + 1)
    return path


def _stowed_throughout(search, start, goal, arm, budget_s, max_expansions) -> SE2Path | None:
    """The arm stowed at the start, the path driven stowed, the arm unstowed at the goal;
    None where either arm motion is not clear or the stowed search finds no path within
    `budget_s` seconds or `max_expansions` expansions (whichever is not None)."""
    modes = search.modes
    down = modes.motion(start, arm, STOWED)
    if down is None or (budget_s is not None and budget_s <= 0):
        return None
    limit = search.config.max_expansions if max_expansions is None else max_expansions
    if limit < 1:
        return None
    stowed = type(search)(
        modes.checkers[STOWED], dataclasses.replace(search.config, max_expansions=limit)
    )
    inner = stowed.plan(start, goal, budget_s)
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
