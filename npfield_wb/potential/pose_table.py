"""Grid labels of every cell and heading at once: the footprint-max potential over (x, y, theta).

For one heading the footprint covers a fixed set of cell offsets from the base's cell, so the
minimum SDF under the footprint at every base cell is a minimum filter of the SDF with that set
as its footprint (the configuration-space obstacle of the robot, softened by J_o). At cell
centres this equals :meth:`GridDistance.label` exactly, for all cells in one pass per heading.

The filter runs row by row: each row of a footprint is a few runs of consecutive cells, and the
minimum over a run is a 1-D running minimum, computed once per run width for every heading. Its
cost grows with the rows a footprint spans rather than with its area, which is what makes 2 cm
tables (a footprint of thousands of cells) affordable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import shapely
from numba import njit
from scipy.ndimage import correlate, minimum_filter1d

from npfield_wb.errors import InputError
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.sdf import signed_distance_field
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.grid_distance import footprint_samples
from npfield_wb.se2 import transform_points


@dataclass(frozen=True)
class PoseTable:
    """Footprint-max potential tabulated at cell centres and evenly spaced headings.

    Attributes:
        distance: `(A, H, W) float64` metres, minimum SDF under the footprint.
        potential: `(A, H, W) float64` potential units: J_o of `distance` (or, for the
            integral aggregation, the sum over the covered cells); None for a table built
            without it (`pose_table(..., with_potential=False)`: the SE(2) check reads the
            distance only).
        x0, y0: world metres of the centre of cell `[0, 0]`.
        resolution: metres per cell.
        headings: `(A,)` radians, `-pi + 2 pi k / A`.
    """

    distance: np.ndarray
    potential: np.ndarray | None
    x0: float
    y0: float
    resolution: float
    headings: np.ndarray


def footprint_offsets(footprint: Footprint, thetas, resolution: float) -> list[np.ndarray]:
    """Per heading of `thetas (A,)`, the `(M, 2) int` (row, col) offsets of the cells the
    footprint covers from its base's cell.

    The base sits at a cell centre; a sample point (see `footprint_samples`) at base-frame
    `p` then falls in the cell `floor(R(theta) p / resolution + 1/2)` away.
    """
    points = footprint_samples(footprint, resolution)
    out = []
    for theta in np.atleast_1d(thetas):
        world = transform_points(points, (0.0, 0.0, float(theta)))
        offsets = np.floor(world[:, ::-1] / resolution + 0.5).astype(np.int64)
        out.append(_unique_rows(offsets))
    return out


def _unique_rows(cells: np.ndarray) -> np.ndarray:
    """`np.unique(cells, axis=0)` of `(M, 2)` integer offsets (sorted by row, then column),
    through one integer key per row: a 1-D unique costs a fraction of a row-wise one."""
    low = cells.min(axis=0)
    span = int(cells[:, 1].max() - low[1]) + 1
    keys = np.unique((cells[:, 0] - low[0]) * span + (cells[:, 1] - low[1]))
    return np.column_stack([keys // span + low[0], keys % span + low[1]]).astype(cells.dtype)


def footprint_minimum(field: np.ndarray, offsets: list[np.ndarray], reach: int) -> np.ndarray:
    """Minimum of `field` under each offset set, at every cell at least `reach` from the edge.

    Equals `scipy.ndimage.minimum_filter` with each set as its footprint, cropped by `reach`.

    Args:
        field: `(H, W)`, float64 or an integer dtype.
        offsets: `A` arrays `(M_k, 2) int` of (row, col) offsets, each within `reach`.
        reach: the largest offset magnitude; the output omits this many cells at each edge.

    Returns:
        `(A, H - 2 reach, W - 2 reach)` of the field's dtype, entry `[k, i, j]` the minimum of
        `field[i + reach + dr, j + reach + dc]` over the set k's offsets.
    """
    h, w = field.shape[0] - 2 * reach, field.shape[1] - 2 * reach
    if h <= 0 or w <= 0:
        raise InputError(f"a {field.shape} field has no cell {reach} cells from its edge")
    runs: dict[int, list[tuple[int, int, int]]] = {}  # width -> (set, row offset, first col)
    for k, cells in enumerate(offsets):
        cells = np.asarray(cells)
        if cells.ndim != 2 or cells.shape[1] != 2 or not np.issubdtype(cells.dtype, np.integer):
            raise InputError(f"offset set {k} must be (M, 2) integers, got {cells.shape}")
        if len(cells) == 0:
            raise InputError(f"offset set {k} is empty")
        if np.abs(cells).max() > reach:
            raise InputError(f"offset set {k} reaches beyond {reach} cells")
        cells = _unique_rows(cells)  # sorted by row, then column
        starts = np.ones(len(cells), dtype=bool)
        starts[1:] = (cells[1:, 0] != cells[:-1, 0]) | (cells[1:, 1] != cells[:-1, 1] + 1)
        first = np.flatnonzero(starts)
        widths = np.diff(np.append(first, len(cells)))
        for a, width in zip(first, widths, strict=True):
            runs.setdefault(int(width), []).append((k, int(cells[a, 0]), int(cells[a, 1])))
    # The field's own dtype: a small integer field (`obstacle_inside`'s) moves an eighth of
    # the memory a float64 one does.
    top = np.inf if np.issubdtype(field.dtype, np.floating) else np.iinfo(field.dtype).max
    out = np.full((len(offsets), h, w), top, dtype=field.dtype)
    for width, items in runs.items():
        # Centred window: the minimum over columns [j, j + width) sits at j + width // 2.
        running = minimum_filter1d(field, width, axis=1, mode="nearest")
        at = np.array([(k, reach + dr, reach + c0 + width // 2) for k, dr, c0 in items])
        _lower_into(out, running, at)
    return out


@njit(cache=True)
def _lower_into(out, running, at):
    """`out[k] = min(out[k], running[r : r + H, c : c + W])` for each `(k, r, c)` of `at`."""
    _, h, w = out.shape
    for n in range(len(at)):
        k, r, c = at[n, 0], at[n, 1], at[n, 2]
        for i in range(h):
            dst = out[k, i]
            src = running[r + i, c : c + w]
            for j in range(w):
                a, b = dst[j], src[j]
                dst[j] = b if b < a else a


def check_table_size(
    shape: tuple[int, int],
    resolution: float,
    headings: int,
    pad: int = 0,
    max_values: int = 100_000_000,
) -> None:
    """Refuse a pose table of `shape` `(H, W)` cells larger than `max_values` values."""
    values = headings * (shape[0] + 2 * pad) * (shape[1] + 2 * pad)
    if values > max_values:
        raise InputError(
            f"a pose table of {shape[1]} x {shape[0]} cells at {resolution:g} m and {headings} "
            f"headings holds {values / 1e6:.0f} M values, more than {max_values / 1e6:.0f} M: "
            "use coarser cells or a smaller map"
        )


def pose_table(
    grid: OccupancyGrid,
    footprint: Footprint,
    headings: int = 48,
    config: PotentialConfig | None = None,
    pad: int = 0,
    outside_is_obstacle: bool = True,
    max_values: int = 100_000_000,
    with_potential: bool = True,
) -> PoseTable:
    """Tabulate the grid labels of a footprint over the whole map and `headings` headings.

    Args:
        grid: the map.
        footprint: the robot's footprint (base frame).
        headings: headings over the full turn.
        config: potential settings (`s` defaults to the map's resolution); with the `integral`
            aggregation the potential is the sum of J_o over the covered cells times the cell
            area, as `GridDistance` gives it.
        pad: cells added beyond each edge of the map (so a spline over the table stays valid
            up to the edge).
        outside_is_obstacle: whether cells beyond the map's edge count as obstacles; else
            they are free space, whose distance to the map's obstacles counts as any free
            cell's does.
        max_values: the largest table built (100 M values: 0.8 GB per array, and a spline
            over it several times that); a larger one is refused before any work.
        with_potential: False: the table's `potential` is None (on a large map its J_o is a
            second array as large as the distance, and costs as much again to write).

    Returns:
        The table, `(headings, H + 2 pad, W + 2 pad)`.
    """
    config = config or PotentialConfig(resolution=grid.resolution)
    if headings < 4:
        raise InputError("the pose table needs at least 4 headings")
    check_table_size(grid.shape, grid.resolution, headings, pad, max_values)
    res = grid.resolution
    reach = int(np.ceil(footprint.radius_m / res)) + 2
    border = pad + reach
    sdf = padded_signed_distance(grid, border, outside_is_obstacle)
    angles = -np.pi + 2.0 * np.pi * np.arange(headings) / headings
    offsets = footprint_offsets(footprint, angles, res)
    distance = footprint_minimum(sdf, offsets, reach)
    if not with_potential:
        potential = None
    elif config.aggregation == "max":
        potential = config.potential(distance)
    else:
        crop = slice(reach, -reach)
        cell_potential = config.potential(sdf)
        potential = np.empty_like(distance)
        for k, cells in enumerate(offsets):
            mask = np.zeros((2 * reach + 1, 2 * reach + 1))
            mask[cells[:, 0] + reach, cells[:, 1] + reach] = 1.0
            total = correlate(cell_potential, mask, mode="nearest")
            potential[k] = total[crop, crop] * res**2
    x0 = grid.origin[0] + (0.5 - pad) * res
    y0 = grid.origin[1] + (0.5 - pad) * res
    return PoseTable(distance, potential, x0, y0, res, angles)


def padded_signed_distance(
    grid: OccupancyGrid, border: int, outside_is_obstacle: bool = True
) -> np.ndarray:
    """`(H + 2 border, W + 2 border) float64` metres: the map's signed distance field with
    `border` cells beyond each edge, which are obstacles (`-resolution / 2`, the value of a
    blocked cell at the border) or free space (their distance to the map's obstacles)."""
    if outside_is_obstacle:
        return np.pad(signed_distance_field(grid), border, constant_values=-0.5 * grid.resolution)
    return signed_distance_field(grid.framed(border))


def obstacle_inside(
    grid: OccupancyGrid, footprint: Footprint, headings: int, depth_m: float
) -> np.ndarray:
    """Per heading and cell, whether a blocked cell's centre lies more than `depth_m` inside
    the footprint, with the base at that cell centre and heading (the pose table's bins).

    The pose table's least SDF cannot tell a wall one or two cells thick that crosses the
    footprint from one that only grazes it: in such a wall no cell's SDF is below
    `-resolution / 2`. This table can: it is the footprint eroded by `depth_m`, slid over the
    blocked cells. Cells beyond the map's edge count as free here (they hold no obstacle to
    be inside the footprint).

    Args:
        grid: the map.
        footprint: the footprint (base frame).
        headings: headings over the full turn, `-pi + 2 pi k / headings` as `pose_table`'s.
        depth_m: metres; 0 or more.

    Returns:
        `(headings, H, W) bool`.
    """
    if not (np.isfinite(depth_m) and depth_m >= 0):
        raise InputError(f"the depth inside the footprint must be >= 0 m, got {depth_m}")
    res = grid.resolution
    reach = int(np.ceil(footprint.radius_m / res)) + 2
    eroded = footprint.polygon.buffer(-depth_m)
    rows, cols = np.mgrid[-reach : reach + 1, -reach : reach + 1]
    offsets = np.column_stack([rows.ravel(), cols.ravel()])
    lattice = offsets[:, ::-1] * res  # (x, y) metres of each cell centre from the base's
    angles = -np.pi + 2.0 * np.pi * np.arange(headings) / headings
    out = np.zeros((headings, *grid.shape), dtype=bool)
    kept, which = [], []
    for k, theta in enumerate(angles):
        base = transform_points(lattice, (0.0, 0.0, -float(theta)))
        inside = shapely.contains_xy(eroded, base[:, 0], base[:, 1])
        if inside.any():
            kept.append(offsets[inside])
            which.append(k)
    if kept:
        field = np.pad((~grid.blocked).astype(np.uint8), reach, constant_values=1)
        out[which] = footprint_minimum(field, kept, reach) == 0
    return out


def refreshed_pose_table(
    table: PoseTable,
    before: OccupancyGrid,
    after: OccupancyGrid,
    footprint: Footprint,
    config: PotentialConfig | None = None,
    pad: int = 0,
    outside_is_obstacle: bool = True,
) -> PoseTable:
    """`pose_table(after, ...)` from the table of `before`, recomputing only what can change:
    the base cells whose footprint covers a cell whose signed distance differs between the
    two maps (a change moves the SDF of the cells it is nearest to, so the part recomputed
    grows with the free space around it). The result equals a full rebuild.

    Args:
        table: the table of `footprint` on `before`, built with the same `config`, `pad`
            and headings.
        before, after: the map then and now (same shape, resolution and origin).
    """
    config = config or PotentialConfig(resolution=after.resolution)
    if config.aggregation != "max":
        return pose_table(
            after,
            footprint,
            len(table.headings),
            config,
            pad,
            outside_is_obstacle,
            with_potential=table.potential is not None,
        )
    if before.shape != after.shape or before.resolution != after.resolution:
        raise InputError("a refreshed pose table needs two maps of one shape and resolution")
    res = after.resolution
    reach = int(np.ceil(footprint.radius_m / res)) + 2
    border = pad + reach
    sdf = padded_signed_distance(after, border, outside_is_obstacle)
    changed = np.argwhere(padded_signed_distance(before, border, outside_is_obstacle) != sdf)
    if len(changed) == 0:
        return table
    height, width = table.distance.shape[1:]
    (r0, c0), (r1, c1) = changed.min(axis=0) - border, changed.max(axis=0) - border
    # Table cell (i, j) is map cell (i - pad, j - pad); its footprint spans `reach` cells.
    i0, i1 = max(0, r0 + pad - reach), min(height, r1 + pad + reach + 1)
    j0, j1 = max(0, c0 + pad - reach), min(width, c1 + pad + reach + 1)
    offsets = footprint_offsets(footprint, table.headings, res)
    part = footprint_minimum(sdf[i0 : i1 + 2 * reach, j0 : j1 + 2 * reach], offsets, reach)
    distance = table.distance.copy()
    distance[:, i0:i1, j0:j1] = part
    potential = None
    if table.potential is not None:
        potential = table.potential.copy()
        potential[:, i0:i1, j0:j1] = config.potential(part)
    return PoseTable(distance, potential, table.x0, table.y0, res, table.headings)
