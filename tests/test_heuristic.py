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
