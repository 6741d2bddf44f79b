"""Grid labels of every cell and heading at once: the footprint-max potential over (x, y, theta).

For one heading the footprint covers a fixed set of cell offsets from the base's cell, so the
minimum SDF under the footprint at every base cell is a minimum filter of the SDF with that set
as its footprint (the configuration-space obstacle of the robot, softened by J_o). At cell
centres this equals :meth:`GridLabeller.label` exactly, for all cells in one pass per heading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import correlate, minimum_filter

from npfield_wb.errors import InputError
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.grid_labels import footprint_samples
from npfield_wb.potential.sdf import signed_distance_field


@dataclass(frozen=True)
class PoseTable:
    """Footprint-max potential tabulated at cell centres and evenly spaced headings.

    Attributes:
        distance: `(A, H, W) float64` metres, minimum SDF under the footprint.
        potential: `(A, H, W) float64` potential units: J_o of `distance` (or, for the
            integral aggregation, the sum over the covered cells).
        x0, y0: world metres of the centre of cell `[0, 0]`.
        resolution: metres per cell.
        headings: `(A,)` radians, `-pi + 2 pi k / A`.
    """

    distance: np.ndarray
    potential: np.ndarray
    x0: float
    y0: float
    resolution: float
    headings: np.ndarray


def footprint_offsets(footprint: Footprint, theta: float, resolution: float) -> np.ndarray:
    """`(M, 2) int` (row, col) offsets of the cells the footprint covers from its base's cell.

    The base sits at a cell centre; a sample point (see `footprint_samples`) at base-frame
    `p` then falls in the cell `floor(R(theta) p / resolution + 1/2)` away.
    """
    points = footprint_samples(footprint, resolution)
    c, s = np.cos(theta), np.sin(theta)
    wx = c * points[:, 0] - s * points[:, 1]
    wy = s * points[:, 0] + c * points[:, 1]
    offsets = np.column_stack(
        [np.floor(wy / resolution + 0.5), np.floor(wx / resolution + 0.5)]
    ).astype(np.int64)
    return np.unique(offsets, axis=0)


def pose_table(
    grid: OccupancyGrid,
    footprint: Footprint,
    headings: int = 48,
    config: PotentialConfig | None = None,
    pad: int = 0,
    outside_is_obstacle: bool = True,
) -> PoseTable:
    """Tabulate the grid labels of a footprint over the whole map and `headings` headings.

    Args:
        grid: the map.
        footprint: the robot's footprint (base frame).
        headings: headings over the full turn.
        config: potential settings (`s` defaults to the map's resolution); with the `integral`
            aggregation the potential is the sum of J_o over the covered cells times the cell
            area, as `GridLabeller` gives it.
        pad: cells added beyond each edge of the map (so a spline over the table stays valid
            up to the edge).
        outside_is_obstacle: whether cells beyond the map's edge count as obstacles.

    Returns:
        The table, `(headings, H + 2 pad, W + 2 pad)`.
    """
    config = config or PotentialConfig(resolution=grid.resolution)
    if headings < 4:
        raise InputError("the pose table needs at least 4 headings")
    res = grid.resolution
    reach = int(np.ceil(footprint.radius_m / res)) + 2
    border = pad + reach
    outside = -0.5 * res if outside_is_obstacle else np.inf
    sdf = np.pad(signed_distance_field(grid), border, constant_values=outside)
    angles = -np.pi + 2.0 * np.pi * np.arange(headings) / headings
    distance = np.empty((headings, grid.height + 2 * pad, grid.width + 2 * pad))
    integral = np.empty_like(distance) if config.aggregation == "integral" else None
    cell_potential = config.potential(sdf) if integral is not None else None
    crop = slice(reach, -reach)
    for k, theta in enumerate(angles):
        offsets = footprint_offsets(footprint, theta, res)
        mask = np.zeros((2 * reach + 1, 2 * reach + 1), dtype=bool)
        mask[offsets[:, 0] + reach, offsets[:, 1] + reach] = True
        distance[k] = minimum_filter(sdf, footprint=mask, mode="nearest")[crop, crop]
        if integral is not None:
            total = correlate(cell_potential, mask.astype(float), mode="nearest")
            integral[k] = total[crop, crop] * res**2
    x0 = grid.origin[0] + (0.5 - pad) * res
    y0 = grid.origin[1] + (0.5 - pad) * res
    potential = config.potential(distance) if integral is None else integral
    return PoseTable(distance, potential, x0, y0, res, angles)
