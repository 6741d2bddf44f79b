"""Per-cell signed distance of an occupancy grid."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import distance_transform_edt

from npfield_wb.maps.grid import OccupancyGrid


def signed_distance_field(grid: OccupancyGrid) -> np.ndarray:
    """Signed distance (metres) of every cell centre to the obstacle border.

    A free cell's value is the distance from its centre to the nearest blocked cell's centre
    minus half a cell; a blocked cell's is minus (distance to the nearest free cell's centre
    minus half a cell). The border thus lies half-way between neighbouring free and blocked
    centres, at zero. Cells beyond the map's edge do not count as obstacles. Generated maps are
    closed by walls; a loaded map may not be (a MovingAI map's edge is open), and callers that
    need its outside blocked close it (`OccupancyGrid.closed`) or pad with their own value
    (pose tables, grid labels, windows).

    Args:
        grid: the occupancy grid (its `blocked` cells are the obstacles).

    Returns:
        `(H, W) float64` metres, positive in free space, negative in obstacles. All-free maps
        give `+inf`, all-blocked maps `-inf`.
    """
    blocked = grid.blocked
    res = grid.resolution
    half = 0.5 * res
    if not blocked.any():
        return np.full(blocked.shape, np.inf)
    if blocked.all():
        return np.full(blocked.shape, -np.inf)
    outside = distance_transform_edt(~blocked) * res - half  # free cells: to nearest blocked
    inside = distance_transform_edt(blocked) * res - half  # blocked cells: to nearest free
    return np.where(blocked, -inside, outside)


def sample_free_near_obstacles(
    grid: OccupancyGrid,
    count: int,
    rng: np.random.Generator,
    within_m: float = 1.5,
    beyond_m: float = 0.0,
    jitter: bool = False,
) -> np.ndarray:
    """World points on free cells whose signed distance lies in `(beyond_m, within_m)`.

    Where no cell qualifies, any free cell is used.

    Args:
        grid: the map.
        count: number of points.
        rng: random generator.
        within_m: upper bound of the cells' distance to the nearest obstacle, metres.
        beyond_m: lower bound, metres.
        jitter: spread points uniformly over their cells instead of at the centres.

    Returns:
        `(count, 2)` metres.
    """
    sdf = signed_distance_field(grid)
    cells = np.argwhere((sdf > beyond_m) & (sdf < within_m))
    if len(cells) == 0:
        cells = np.argwhere(sdf > 0)
    if len(cells) == 0:
        from npfield_wb.errors import NPFieldError

        raise NPFieldError(f"map {grid.name!r} has no free cell")
    picks = cells[rng.integers(len(cells), size=count)]
    points = grid.cell_centers(picks[:, 0], picks[:, 1])
    if jitter:
        points = points + rng.uniform(-0.5, 0.5, (count, 2)) * grid.resolution
    return points
