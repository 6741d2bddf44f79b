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
    centres, at zero. Cells beyond the map's edge do not count as obstacles: maps generated or
    loaded here are closed by walls or are windows whose edge is handled by the caller.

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
