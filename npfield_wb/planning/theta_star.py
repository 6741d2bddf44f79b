"""Theta*: any-angle A* on an occupancy grid, and the inflation it plans on."""

from __future__ import annotations

import heapq
import math

import numpy as np
from scipy.ndimage import distance_transform_edt

from npfield_wb.errors import InputError, NoPathError
from npfield_wb.maps.grid import OccupancyGrid

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


def inflate(grid: OccupancyGrid, radius_m: float) -> np.ndarray:
    """Cells whose centre lies within `radius_m` of a blocked cell's centre; `(H, W) bool`."""
    if not math.isfinite(radius_m):
        raise InputError(f"the inflation radius must be a finite number, got {radius_m}")
    if radius_m <= 0:
        return grid.blocked.copy()
    distance = distance_transform_edt(~grid.blocked) * grid.resolution
    return distance <= radius_m


def line_of_sight(blocked: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether the segment between the centres of cells `a` and `b` (row, col) crosses only free
    cells (every cell the segment passes through, corners included, is checked)."""
    (r0, c0), (r1, c1) = a, b
    dr, dc = r1 - r0, c1 - c0
    steps = 2 * max(abs(dr), abs(dc)) + 1
    t = np.linspace(0.0, 1.0, steps + 1)
    rows = r0 + 0.5 + t * dr
    cols = c0 + 0.5 + t * dc
    eps = 1e-9
    cells = set()
    for dy in (-eps, eps):
        for dx in (-eps, eps):
            cells.update(
                zip(
                    np.floor(rows + dy).astype(int).tolist(),
                    np.floor(cols + dx).astype(int).tolist(),
                    strict=True,
                )
            )
    height, width = blocked.shape
    for r, c in cells:
        if not (0 <= r < height and 0 <= c < width) or blocked[r, c]:
            return False
    return True


def _search(blocked: np.ndarray, start, goal, any_angle: bool):
    height, width = blocked.shape
    for name, (r, c) in (("start", start), ("goal", goal)):
        if not (0 <= r < height and 0 <= c < width):
            raise InputError(f"the {name} lies outside the map")
        if blocked[r, c]:
            raise NoPathError(f"the {name} lies in an obstacle (or within the robot's inflation)")

    def h(cell):
        return math.hypot(cell[0] - goal[0], cell[1] - goal[1])

    g = {start: 0.0}
    parent = {start: start}
    heap = [(h(start), 0.0, start)]
    closed = set()
    while heap:
        _, _, cell = heapq.heappop(heap)
        if cell in closed:
            continue
        if cell == goal:
            path = [cell]
            while path[-1] != start:
                path.append(parent[path[-1]])
            return path[::-1]
        closed.add(cell)
        for dr, dc in _NEIGHBOURS:
            nb = (cell[0] + dr, cell[1] + dc)
            if not (0 <= nb[0] < height and 0 <= nb[1] < width) or blocked[nb] or nb in closed:
                continue
            if dr and dc and (blocked[cell[0] + dr, cell[1]] or blocked[cell[0], cell[1] + dc]):
                continue  # no corner cutting
            via = parent[cell]
            if any_angle and line_of_sight(blocked, via, nb):
                candidate = g[via] + math.hypot(nb[0] - via[0], nb[1] - via[1])
                source = via
            else:
                candidate = g[cell] + math.hypot(dr, dc)
                source = cell
            if candidate < g.get(nb, math.inf) - 1e-12:
                g[nb] = candidate
                parent[nb] = source
                heapq.heappush(heap, (candidate + h(nb), candidate, nb))
    return None


def plan_cells(blocked: np.ndarray, start, goal, any_angle: bool = True):
    """Cell path `[(row, col), ...]` from start to goal, or None; A* when `any_angle` is False."""
    return _search(np.asarray(blocked, dtype=bool), tuple(start), tuple(goal), any_angle)


def _point(xy, name: str) -> np.ndarray:
    """`(2,)` finite metres, or an `InputError` that names the `name` point."""
    point = np.asarray(xy, dtype=float).reshape(-1)
    if point.shape != (2,) or not np.isfinite(point).all():
        raise InputError(f"the {name} must be two finite numbers x, y, got {point.tolist()}")
    return point


def theta_star(
    grid: OccupancyGrid, start_xy, goal_xy, inflation_m: float = 0.0, any_angle: bool = True
) -> np.ndarray | None:
    """Any-angle path between world points on the grid inflated by `inflation_m`.

    Returns:
        `(K, 2)` metres: the start, the turning points and the goal; None when no path exists.

    Raises:
        InputError: the start or the goal lies outside the map.
        NoPathError: the start or the goal lies in an obstacle of the inflated map.
    """
    blocked = inflate(grid, inflation_m)
    start_xy, goal_xy = (_point(p, name) for p, name in ((start_xy, "start"), (goal_xy, "goal")))
    start, goal = grid.cell_of(start_xy), grid.cell_of(goal_xy)
    cells = plan_cells(
        blocked, (int(start[0]), int(start[1])), (int(goal[0]), int(goal[1])), any_angle
    )
    if cells is None:
        return None
    points = grid.cell_centers(np.array([c[0] for c in cells]), np.array([c[1] for c in cells]))
    points[0], points[-1] = start_xy, goal_xy
    return np.asarray(points, dtype=float)
