"""Generated planning problems: a map with narrow passages, a start and a goal."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import NPFieldError
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.maps.generate import MAP_KINDS, MapGeneratorConfig, generate_map
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.sdf import signed_distance_field
from npfield_wb.planning.theta_star import theta_star
from npfield_wb.potential.grid_distance import GridDistance


@dataclass(frozen=True)
class Scenario:
    """A planning problem.

    Attributes:
        grid: the map.
        start, goal: `(3,)` world `x, y` metres and heading radians.
        name: a label.
    """

    grid: OccupancyGrid
    start: np.ndarray
    goal: np.ndarray
    name: str


def generated_scenario(
    seed: int,
    size_m: float = 14.0,
    clearance_m: float = 0.7,
    min_distance_m: float = 6.0,
    inflation_m: float = 0.35,
    footprints: Sequence[Footprint] = (),
) -> Scenario:
    """A seeded map (corridors for even seeds, city for odd) with a start and goal far apart
    (see `scenario_on_map`)."""
    kind = MAP_KINDS[(seed + 1) % 2]
    grid = generate_map(seed, MapGeneratorConfig(kind=kind, size_m=(size_m, size_m)))
    return scenario_on_map(
        grid, seed, clearance_m, min_distance_m, inflation_m, footprints=footprints
    )


def scenario_on_map(
    grid: OccupancyGrid,
    seed: int,
    clearance_m: float = 0.7,
    min_distance_m: float = 6.0,
    inflation_m: float = 0.35,
    name: str | None = None,
    footprints: Sequence[Footprint] = (),
    footprint_clearance_m: float = 0.1,
) -> Scenario:
    """A start and goal on `grid`, drawn with `seed`.

    Start and goal lie at least `clearance_m` from obstacles and `min_distance_m` apart, with
    a Theta* path between them on the map inflated by `inflation_m`; the start heading points
    along the path, the goal heading along its last segment. Each of `footprints` (the arm
    poses a study will drive) keeps `footprint_clearance_m` (grid distance) at both poses: a
    problem whose start already collides for one arm is no problem for that arm.

    Raises:
        NPFieldError: no such pair in 200 draws.
    """
    sdf = signed_distance_field(grid)
    cells = np.argwhere(sdf >= clearance_m)
    if len(cells) < 2:
        raise NPFieldError(f"map {grid.name} has no room for a start and a goal")
    rng = np.random.default_rng([seed, 7])
    labeller = GridDistance(grid) if footprints else None
    for _ in range(200):
        a, b = cells[rng.integers(len(cells), size=2)]
        start, goal = grid.cell_centers(*a), grid.cell_centers(*b)
        if np.linalg.norm(goal - start) < min_distance_m:
            continue
        path = theta_star(grid, start, goal, inflation_m)
        if path is None:
            continue
        heading = np.arctan2(*(path[1] - path[0])[::-1])
        final = np.arctan2(*(path[-1] - path[-2])[::-1])
        poses = np.array([np.r_[start, heading], np.r_[goal, final]])
        if labeller is not None and any(
            labeller.label(fp, poses)[0].min() < footprint_clearance_m for fp in footprints
        ):
            continue
        return Scenario(grid, poses[0], poses[1], name or grid.name)
    raise NPFieldError(f"no connected start and goal found on {grid.name}")
