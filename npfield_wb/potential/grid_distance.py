"""Grid labels (the paper's method): place the footprint on the SDF grid, take the worst cell."""

from __future__ import annotations

import numpy as np
import shapely

from npfield_wb.errors import InputError
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.sdf import signed_distance_field
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.se2 import as_poses, transform_points

GRID_BOUND_CELLS = float(np.sqrt(2.0)) - 0.25
"""Cells by which the grid distance of a footprint's sample points (`GridDistance.label`) can
exceed the exact whole-body distance, so `label - GRID_BOUND_CELLS * h` bounds the exact one
from below wherever it is positive (`GridDistance.lower_bound`).

Proof. Obstacles are tall boxes, so the exact distance is the planar one between the footprint
`F` (the floor shadows of the hulls Coal measures) and the union `B` of the blocked squares of
side `h`. A free cell with centre `o` has `sdf = |o - b| - h/2`, `b` the nearest blocked
centre, and every point of a blocked square lies within `h / sqrt(2)` of its centre, so
`dist(o, B) >= sdf + h/2 - h / sqrt(2)` (the grid SDF's own overestimate, up to 0.21 h). A
sample point lies within `h / sqrt(2)` of its cell's centre, so it is at least
`sdf - (sqrt(2) - 1/2) h` from `B`; every point of `F`'s outline lies within `h / 4` of an
outline sample (they are `h / 2` apart), which gives the bound on the outline, hence on `F`
where `F` and `B` do not overlap. They cannot overlap with a positive bound: a blocked square
that meets `F` but not its outline lies inside `F`, and its centre is within `h / sqrt(2)` of
an image-cell centre that is either a sample (inside `F`) or separated from it by the outline,
so some sample has `sdf <= (sqrt(2) - 1/4) h`. The worst case, about 1.16 cells, is a sample
in a cell's corner next to a blocked cell's far corner (`tests/test_safety_filter.py`
searches for it)."""


def footprint_samples(footprint: Footprint, resolution: float) -> np.ndarray:
    """Points that stand for the footprint on a grid of the given resolution.

    The centres of a footprint image at the grid's cell size, plus points every half cell along
    the outline of the union (so thin tips that fall between centres still count).

    Returns:
        `(M, 2) float64` metres, base frame.
    """
    size = 2 * int(np.ceil(footprint.radius_m / resolution)) + 2
    rows, cols = np.nonzero(footprint.image(resolution, size))
    centres = np.column_stack(
        [(cols - size / 2 + 0.5) * resolution, (rows - size / 2 + 0.5) * resolution]
    )
    outline = shapely.segmentize(footprint.polygon.boundary, resolution / 2.0)
    return np.concatenate([centres, shapely.get_coordinates(outline)])


class GridDistance:
    """Footprint-max (or integral) potential of base poses on one map, vectorised over poses.

    Args:
        grid: the map.
        config: potential settings (`s` defaults to the map's resolution).
        outside_is_obstacle: whether footprint points beyond the map's edge count as obstacles.
    """

    def __init__(
        self, grid: OccupancyGrid, config: PotentialConfig | None = None, outside_is_obstacle=True
    ):
        self.grid = grid
        self.config = config or PotentialConfig(resolution=grid.resolution)
        self.sdf = signed_distance_field(grid)
        self.outside_is_obstacle = outside_is_obstacle
        outside = -0.5 * grid.resolution if outside_is_obstacle else np.inf
        padded = np.pad(self.sdf, 1, constant_values=outside)
        self._padded_sdf = padded.ravel()
        self._padded_potential = self.config.potential(padded).ravel()

    def label(
        self, footprint: Footprint, poses: np.ndarray, chunk: int = 4096
    ) -> tuple[np.ndarray, np.ndarray]:
        """Grid signed distance and potential of a footprint at many base poses.

        Args:
            footprint: the robot's footprint (base frame).
            poses: `(N, 3)` world `x, y` metres, `theta` radians.
            chunk: poses handled per vectorised step (bounds memory).

        Returns:
            `(distance (N,), potential (N,))`: the minimum SDF over the covered cells (metres)
            and the aggregated J_o (the maximum, or for `integral` the sum times cell area).
        """
        points = footprint_samples(footprint, self.grid.resolution)
        return self.label_points(points, poses, chunk)

    def lower_bound(self, points: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """`(N,)` metres that the exact whole-body distance at `poses (N, 3)` is not below
        where this is positive: the grid distance of the footprint's sample points `(M, 2)`
        (`footprint_samples`) less `GRID_BOUND_CELLS` cells."""
        poses = as_poses(poses)
        points = np.asarray(points, dtype=float)
        height, width = self.grid.shape
        res, (x0, y0) = self.grid.resolution, self.grid.origin
        c, s = np.cos(poses[:, 2:3]), np.sin(poses[:, 2:3])
        # The same cells as `label_points` (padded grid, the border ring beyond the edge), the
        # distance alone: the bound is asked for often, a few poses at a time.
        wx = poses[:, :1] + c * points[:, 0] - s * points[:, 1]
        wy = poses[:, 1:2] + s * points[:, 0] + c * points[:, 1]
        col = np.clip(np.floor((wx - x0) / res), -1, width).astype(np.int64) + 1
        row = np.clip(np.floor((wy - y0) / res), -1, height).astype(np.int64) + 1
        least = self._padded_sdf[row * (width + 2) + col].min(axis=1)
        return least - GRID_BOUND_CELLS * res

    def label_points(
        self, points: np.ndarray, poses: np.ndarray, chunk: int = 4096
    ) -> tuple[np.ndarray, np.ndarray]:
        """`label` for footprint sample points `(M, 2)` metres, base frame, computed before
        (`footprint_samples`), as a caller that checks one footprint often keeps them."""
        poses = as_poses(poses)
        if not (isinstance(chunk, int) and chunk >= 1):
            raise InputError(f"chunk must be a positive integer, got {chunk}")
        distance = np.empty(len(poses))
        potential = np.empty(len(poses))
        height, width = self.grid.shape
        res, (x0, y0) = self.grid.resolution, self.grid.origin
        for start in range(0, len(poses), chunk):
            block = poses[start : start + chunk]
            world = transform_points(points, block)
            wx, wy = world[..., 0], world[..., 1]
            # Indices into the padded grid: anything beyond the edge lands on the border ring.
            col = np.clip(np.floor((wx - x0) / res), -1, width).astype(np.int64) + 1
            row = np.clip(np.floor((wy - y0) / res), -1, height).astype(np.int64) + 1
            flat = row * (width + 2) + col
            d = self._padded_sdf[flat]
            distance[start : start + chunk] = d.min(axis=1)
            if self.config.aggregation == "max":
                potential[start : start + chunk] = self.config.potential(d.min(axis=1))
            else:
                # Each covered cell counts once, however many sample points fall in it.
                flat.sort(axis=1)
                first = np.ones(flat.shape, dtype=bool)
                first[:, 1:] = flat[:, 1:] != flat[:, :-1]
                total = (self._padded_potential[flat] * first).sum(axis=1)
                potential[start : start + chunk] = total * res**2
        return distance, potential
