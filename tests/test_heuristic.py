"""The SE(2) search's estimates: the 2D cost-to-go and the relaxed (heading, cell) problem."""

import math

import numpy as np
import pytest

from npfield_wb.planning.heuristic import RelaxedCostToGo, cost_to_go_2d


def test_cost_to_go_is_the_8_connected_distance():
    free = np.ones((5, 5), dtype=bool)
    free[1:4, 2] = False
    field = cost_to_go_2d(free, 2 * 5 + 0, 1.0)
    assert field[2, 0] == 0
    assert field[2, 1] == pytest.approx(1.0)
    assert field[2, 2] == np.inf
    # Around the wall: (2, 0) -> (1, 1) -> (0, 2) -> (1, 3) -> (2, 4).
    assert field[2, 4] == pytest.approx(4 * math.sqrt(2))


def relaxed(possible, **kw):
    settings = dict(
        resolution=1.0,
        groups=4,
        rotation_cost_m=0.15,
        uncertain_factor=1.0,
        clearance_m=0.5,
        clearance_weight=0.0,
        lateral_factor=1.0,
    )
    settings.update(kw)
    distance = np.where(possible, 1.0, -1.0)
    return RelaxedCostToGo(possible, possible, distance, **settings)


def corridor(open_bins=None):
    """8 headings x a 1 x 5 corridor; its middle cell may be clear only at `open_bins`."""
    possible = np.ones((8, 1, 5), dtype=bool)
    possible[:, 0, 2] = False
    for k in open_bins or ():
        possible[k, 0, 2] = True
    return possible


def test_a_cell_clear_at_one_heading_costs_the_turns_to_it_and_back():
    # Bin 0 lies in group 0 and, one bin on, in group 3: heading group 1 must turn to group 0
    # (one group) to cross the middle cell and back to group 1 at the goal.
    problem = relaxed(corridor(open_bins=[0]))
    field = problem.field(problem.node(2, 0, 4))  # goal: group 1, last cell
    turn = 0.15 * 2 * math.pi / 4
    assert field.flat[problem.node(2, 0, 0)] == pytest.approx(4.0 + 2 * turn)
    # The same start in a group that passes needs no turn.
    open_field = problem.field(problem.node(0, 0, 4))
    assert open_field.flat[problem.node(0, 0, 0)] == pytest.approx(4.0)


def test_a_cell_clear_at_no_heading_closes_the_corridor():
    problem = relaxed(corridor())
    field = problem.field(problem.node(0, 0, 4))
    assert np.isinf(field.flat[problem.node(0, 0, 0)])
    assert field.flat[problem.node(0, 0, 3)] == pytest.approx(1.0)


def test_uncertain_and_sideways_steps_cost_more():
    possible = np.ones((8, 1, 5), dtype=bool)
    likely = possible.copy()
    likely[:, 0, 1:4] = False
    distance = np.ones(possible.shape)
    settings = dict(resolution=1.0, groups=8, rotation_cost_m=0.15, clearance_m=0.5)
    problem = RelaxedCostToGo(
        possible,
        likely,
        distance,
        uncertain_factor=3.0,
        clearance_weight=0.0,
        lateral_factor=1.0,
        **settings,
    )
    # Bin 0 (heading -pi) drives along the corridor; four steps touch uncertain cells.
    field = problem.field(problem.node(0, 0, 4))
    assert field.flat[problem.node(0, 0, 0)] == pytest.approx(4 * 3.0)
    sideways = RelaxedCostToGo(
        possible,
        possible,
        distance,
        uncertain_factor=1.0,
        clearance_weight=0.0,
        lateral_factor=5.0,
        **settings,
    )
    # Bin 2 (heading -pi / 2) faces across the corridor: sliding costs 5 a cell, turning one
    # bin (45 degrees) to a heading within 45 + 22.5 degrees of the corridor and back is cheaper.
    across = sideways.field(sideways.node(2, 0, 4))
    turns = 2 * 0.15 * 2 * math.pi / 8
    assert across.flat[sideways.node(2, 0, 0)] == pytest.approx(4.0 + turns)


def scipy_relaxed_field(problem, possible, likely, distance, settings, goal, limit=np.inf):
    """The relaxed problem's cost-to-go by SciPy's Dijkstra over the explicit graph: every
    edge the compiled Dijkstra walks, written out (the reference it must equal bit for bit)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    groups, h, w = problem.shape
    a = possible.shape[0]
    best = distance.reshape(groups, a // groups, h, w).max(axis=1)
    cm, cw = settings["clearance_m"], settings["clearance_weight"]
    factor = 1.0 + cw * np.clip(cm - best, 0.0, cm)
    every = likely.reshape(groups, a // groups, h, w).all(axis=1)
    factor *= np.where(every, 1.0, settings["uncertain_factor"])
    widened = possible | np.roll(possible, 1, axis=0) | np.roll(possible, -1, axis=0)
    factor[~widened.reshape(groups, a // groups, h, w).any(axis=1)] = np.inf
    index = np.arange(groups * h * w).reshape(groups, h, w)
    res = settings["resolution"]
    rows, cols, costs = [], [], []
    for g in range(groups):
        for r in range(h):
            for c in range(w):
                for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
                    rr, cc = r + dr, c + dc
                    if not (0 <= rr < h and 0 <= cc < w):
                        continue
                    lat = 1.0 if problem._aligned(dr, dc)[g] else settings["lateral_factor"]
                    cost = res * math.hypot(dr, dc) * max(factor[g, r, c], factor[g, rr, cc]) * lat
                    if np.isfinite(cost):
                        rows.append(index[g, r, c]), cols.append(index[g, rr, cc])
                        costs.append(cost)
                turn = settings["rotation_cost_m"] * 2 * math.pi / groups
                g2 = (g + 1) % groups
                cost = turn * max(factor[g, r, c], factor[g2, r, c])
                if np.isfinite(cost):
                    rows.append(index[g, r, c]), cols.append(index[g2, r, c])
                    costs.append(cost)
    n = groups * h * w
    graph = coo_matrix((costs, (rows, cols)), shape=(n, n)).tocsr()
    return dijkstra(graph, directed=False, indices=goal, limit=limit).reshape(problem.shape)


def test_the_compiled_dijkstra_is_scipys_bit_for_bit_and_a_kept_field_serves_a_shorter_reach():
    rng = np.random.default_rng(7)
    possible = rng.uniform(size=(24, 9, 11)) > 0.25
    likely = possible & (rng.uniform(size=possible.shape) > 0.3)
    distance = rng.uniform(-0.2, 0.8, size=possible.shape)
    settings = dict(
        resolution=0.1,
        groups=6,
        rotation_cost_m=0.15,
        uncertain_factor=20.0,
        clearance_m=0.5,
        clearance_weight=5.0,
        lateral_factor=20.0,
    )
    problem = RelaxedCostToGo(possible, likely, distance, **settings)
    reached = []
    for goal in (0, 123, problem.node(13, 4, 5)):
        for limit in (np.inf, 1.5):
            mine = RelaxedCostToGo(possible, likely, distance, **settings).field(goal, limit)
            scipys = scipy_relaxed_field(problem, possible, likely, distance, settings, goal, limit)
            assert np.array_equal(mine, scipys)
            reached.append(int(np.isfinite(mine).sum()))
    assert max(reached) > 100  # the graph is connected enough to compare many sums
    # A field kept for the goal out to a longer reach gives the shorter one exactly.
    full = problem.field(123)
    assert not full.flags.writeable
    assert np.array_equal(
        problem.field(123, 1.0),
        scipy_relaxed_field(problem, possible, likely, distance, settings, 123, 1.0),
    )
    assert problem.field(123) is full  # kept: a replan to the same goal runs no Dijkstra


def test_the_2d_estimate_is_scipys_bit_for_bit():
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import dijkstra

    free = np.random.default_rng(3).uniform(size=(13, 17)) > 0.3
    free[6, 8] = True
    h, w = free.shape
    rows, cols, costs = [], [], []
    for r in range(h):
        for c in range(w):
            for dr, dc in ((0, 1), (1, 0), (1, 1), (1, -1)):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and free[r, c] and free[rr, cc]:
                    rows.append(r * w + c), cols.append(rr * w + cc)
                    costs.append(math.hypot(dr, dc) * 0.05)
    graph = coo_matrix((costs, (rows, cols)), shape=(h * w,) * 2).tocsr()
    expected = dijkstra(graph, directed=False, indices=6 * w + 8).reshape(h, w)
    assert np.array_equal(cost_to_go_2d(free, 6 * w + 8, 0.05), expected)
