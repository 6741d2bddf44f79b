"""The occupancy-grid type shared by every layer.

Frame convention: the world frame's origin is `origin`, the lower-left corner of the lower-left
cell; x runs along columns, y up along rows. Row 0 of every array is the bottom row of the world
(loaders flip images whose first row is the top). The centre of cell `(row, col)` is
`origin + ((col + 0.5) * resolution, (row + 0.5) * resolution)`.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from npfield_wb.errors import InputError


def _cells(cells, name: str, what: str) -> np.ndarray:
    """`cells` as a bool array (non-zero is set), refusing what is not a number (a string,
    whose every non-empty value would count as set) and NaN."""
    raw = np.asarray(cells)
    if raw.dtype == bool:
        return raw
    if not np.issubdtype(raw.dtype, np.number):
        raise InputError(f"map {name!r}: the {what} must hold numbers, not {raw.dtype}")
    if np.issubdtype(raw.dtype, np.inexact) and not np.isfinite(raw).all():
        raise InputError(f"map {name!r}: the {what} holds NaN or infinite cells")
    return raw.astype(bool)


@dataclass(frozen=True, eq=False)
class OccupancyGrid:
    """A 2D occupancy grid.

    Attributes:
        occupied: `(H, W) bool`, cells known to be occupied.
        resolution: metres per cell.
        origin: `(2,)` metres, world position of the lower-left corner of cell (0, 0).
        unknown: `(H, W) bool`, cells neither known free nor occupied (None: all known).
        unknown_is_obstacle: whether `blocked` counts unknown cells as obstacles (default True).
        name: a label for messages and manifests (a file name, a generator seed).
    """

    occupied: np.ndarray
    resolution: float
    origin: tuple[float, float] = (0.0, 0.0)
    unknown: np.ndarray | None = None
    unknown_is_obstacle: bool = True
    name: str = ""
    _blocked: np.ndarray = field(init=False, repr=False)

    def __post_init__(self):
        occupied = _cells(self.occupied, self.name, "occupancy")
        if occupied.ndim != 2 or occupied.size == 0:
            raise InputError(f"map {self.name!r}: occupancy must be a non-empty 2D array")
        try:
            resolution = float(self.resolution)
            origin = tuple(float(v) for v in self.origin)
        except (TypeError, ValueError):
            raise InputError(
                f"map {self.name!r}: resolution must be a number and origin two numbers, got "
                f"{self.resolution!r} and {self.origin!r}"
            ) from None
        if not (np.isfinite(resolution) and resolution > 0):
            raise InputError(
                f"map {self.name!r}: resolution must be positive, got {self.resolution}"
            )
        if len(origin) != 2 or not all(np.isfinite(origin)):
            raise InputError(f"map {self.name!r}: origin must be two finite numbers")
        unknown = None
        if self.unknown is not None:
            unknown = _cells(self.unknown, self.name, "unknown mask")
            if unknown.shape != occupied.shape:
                raise InputError(f"map {self.name!r}: unknown mask shape differs from the map's")
            unknown = unknown & ~occupied
        blocked = (
            occupied | unknown if (unknown is not None and self.unknown_is_obstacle) else occupied
        )
        for name, value in (
            ("occupied", occupied),
            ("unknown", unknown),
            ("origin", origin),
            ("resolution", float(self.resolution)),
            ("_blocked", blocked),
        ):
            object.__setattr__(self, name, value)
        for array in (occupied, unknown, blocked):
            if array is not None:
                array.setflags(write=False)

    @property
    def blocked(self) -> np.ndarray:
        """`(H, W) bool`: occupied cells, and unknown ones when `unknown_is_obstacle`."""
        return self._blocked

    @property
    def shape(self) -> tuple[int, int]:
        return self.occupied.shape

    @property
    def height(self) -> int:
        return self.occupied.shape[0]

    @property
    def width(self) -> int:
        return self.occupied.shape[1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """`(xmin, ymin, xmax, ymax)` metres covered by the grid."""
        x0, y0 = self.origin
        return (x0, y0, x0 + self.width * self.resolution, y0 + self.height * self.resolution)

    def counts(self) -> dict[str, int]:
        """Cell counts: `occupied`, `free`, `unknown`."""
        unknown = int(self.unknown.sum()) if self.unknown is not None else 0
        occupied = int(self.occupied.sum())
        return {
            "occupied": occupied,
            "free": self.occupied.size - occupied - unknown,
            "unknown": unknown,
        }

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Row and column indices (int64, possibly outside the grid) of world points `(..., 2)`."""
        xy = np.asarray(xy, dtype=float)
        col = np.floor((xy[..., 0] - self.origin[0]) / self.resolution).astype(np.int64)
        row = np.floor((xy[..., 1] - self.origin[1]) / self.resolution).astype(np.int64)
        return row, col

    def cell_centers(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """World coordinates `(..., 2)` metres of the centres of cells `(rows, cols)`."""
        x = self.origin[0] + (np.asarray(cols) + 0.5) * self.resolution
        y = self.origin[1] + (np.asarray(rows) + 0.5) * self.resolution
        return np.stack(np.broadcast_arrays(x, y), axis=-1)

    def is_blocked_at(
        self, xy: np.ndarray, outside_is_obstacle: bool = True, continue_walls: bool = False
    ) -> np.ndarray:
        """Whether the cells under world points `(..., 2)` are blocked; `(...) bool`. A point
        beyond the map's edge is blocked if `outside_is_obstacle`; with `continue_walls`
        instead, if it lies beyond a side whose every cell is blocked (a wall along that
        side, as a map closed by a frame has), and free beyond an open side."""
        row, col = self.cell_of(xy)
        inside = (row >= 0) & (row < self.height) & (col >= 0) & (col < self.width)
        if continue_walls:
            b = self.blocked
            result = (
                (b[0].all() & (row < 0))
                | (b[-1].all() & (row >= self.height))
                | (b[:, 0].all() & (col < 0))
                | (b[:, -1].all() & (col >= self.width))
            )
        else:
            result = np.full(row.shape, outside_is_obstacle, dtype=bool)
        result[inside] = self.blocked[row[inside], col[inside]]
        return result

    def refined(self, factor: int) -> OccupancyGrid:
        """The same map on cells `factor` times smaller: each cell split into `factor^2`.

        Obstacles keep their shape exactly; what a finer grid changes is how finely distances
        and footprints are sampled on it.
        """
        if not (isinstance(factor, int | np.integer) and factor >= 1):
            raise InputError(f"refinement factor must be a positive integer, got {factor!r}")

        def split(cells):
            return None if cells is None else np.repeat(np.repeat(cells, factor, 0), factor, 1)

        return OccupancyGrid(
            split(self.occupied),
            self.resolution / factor,
            self.origin,
            split(self.unknown),
            self.unknown_is_obstacle,
            name=self.name,
        )

    def closed(self, cells: int) -> OccupancyGrid:
        """This map inside a frame of `cells` occupied cells beyond each edge: what a window
        shows beyond the edge (`window(..., outside_is_obstacle=True)`), made cells that the
        exact distance (`ObstacleBoxes`) and the signed distance field see too. The origin
        moves out by the frame, so every world point keeps its cell, and a window of the
        result equals the same window of this map."""
        return self.framed(cells, occupied=True)

    def framed(self, cells: int, occupied: bool = False) -> OccupancyGrid:
        """This map inside a frame of `cells` known cells beyond each edge, free or
        `occupied` (`closed`); the origin moves out by the frame, so every world point keeps
        its cell. A free frame is what the exact distance sees beyond an open edge."""
        if not (isinstance(cells, (int, np.integer)) and cells >= 0):
            raise InputError(f"a map's frame must be a whole number of cells >= 0, got {cells}")
        occupied = np.pad(self.occupied, cells, constant_values=occupied)
        unknown = None if self.unknown is None else np.pad(self.unknown, cells)
        shift = cells * self.resolution
        return replace(
            self,
            occupied=occupied,
            unknown=unknown,
            origin=(self.origin[0] - shift, self.origin[1] - shift),
        )

    def cropped(self, lo, hi, wall_cuts: bool = False) -> OccupancyGrid:
        """The cells of this map under the world box from `lo (2,)` to `hi (2,)` metres
        (clamped to the map; at least one cell). The origin moves with the first cell, so
        every world point keeps its cell. `wall_cuts`: the cells along each side where the
        box cuts the map count as occupied, so that what lies beyond the cut is an obstacle
        to the exact distance and to the signed distance field too (the map's own edges stay
        as they are)."""
        (r0, r1), (c0, c1) = (
            (int(np.clip(a, 0, n - 1)), int(np.clip(b, 0, n - 1)) + 1)
            for a, b, n in zip(self.cell_of(lo), self.cell_of(hi), self.shape, strict=True)
        )
        if r1 <= r0 or c1 <= c0:
            raise InputError(f"map {self.name!r}: the box from {lo} to {hi} holds no cell")
        occupied = self.occupied[r0:r1, c0:c1].copy()
        cuts = ((r0 > 0, (0, ...)), (r1 < self.height, (-1, ...)))
        cuts += ((c0 > 0, (..., 0)), (c1 < self.width, (..., -1)))
        for cut, edge in cuts:
            if wall_cuts and cut:
                occupied[edge] = True
        unknown = None if self.unknown is None else self.unknown[r0:r1, c0:c1]
        origin = (self.origin[0] + c0 * self.resolution, self.origin[1] + r0 * self.resolution)
        return replace(self, occupied=occupied, unknown=unknown, origin=origin)

    def aligned_center(self, point, size: int) -> np.ndarray:
        """`(2,)` world metres: the centre nearest `point (2,)` of a `size`-cell window at the
        map's resolution whose cells are the map's cells (an even size centres it on a cell
        corner, an odd one on a cell centre), so `window` takes a slice of `blocked`. NPField
        places its run-time windows (`WindowPlacement`) and its training windows so."""
        res = self.resolution
        offset = 0.0 if size % 2 == 0 else 0.5
        origin = np.array(self.origin[:2], dtype=float)
        steps = np.round((np.asarray(point, dtype=float) - origin) / res - offset) + offset
        return origin + steps * res

    def window(
        self,
        center: tuple[float, float],
        size: int,
        resolution: float | None = None,
        outside_is_obstacle: bool = True,
        continue_walls: bool = False,
    ) -> OccupancyGrid:
        """Crop an axis-aligned `size x size` local window centred on a world point.

        When the window's resolution differs from the map's, each window cell is sampled at
        `ceil(window_res / map_res)^2` points and is blocked if any sample is: thin obstacles
        survive downsampling, and upsampling takes the nearest map cell.

        Args:
            center: `(2,)` metres, world position of the window centre.
            size: cells per side (paper: 50 at 0.10 m, 256 at 0.02 m).
            resolution: metres per window cell (default: the map's).
            outside_is_obstacle: what the window shows beyond the map's edge.
            continue_walls: beyond the map's edge, show instead a side that is a wall (all
                its cells blocked) continued outward, and free space beyond an open side.

        Returns:
            A grid whose `blocked` is the window (`unknown` unset), with its world origin.
        """
        res = float(self.resolution if resolution is None else resolution)
        if size <= 0 or not res > 0:
            raise InputError("window size and resolution must be positive")
        cx, cy = (float(v) for v in center)
        x0, y0 = cx - size * res / 2.0, cy - size * res / 2.0
        m = max(1, int(np.ceil(res / self.resolution - 1e-9)))
        if (size * m) ** 2 > 100_000_000:
            raise InputError(
                f"a {size}-cell window at {res:g} m samples {(size * m) ** 2:.3g} points of "
                f"a map at {self.resolution:g} m, more than 1e8: give the map at a resolution "
                "nearer the window's"
            )
        offsets = (np.arange(m) + 0.5) / m * res
        xs = x0 + (np.arange(size)[:, None] * res + offsets[None, :]).reshape(-1)
        ys = y0 + (np.arange(size)[:, None] * res + offsets[None, :]).reshape(-1)
        px, py = np.meshgrid(xs, ys)
        points = np.stack([px, py], axis=-1)
        samples = self.is_blocked_at(points, outside_is_obstacle, continue_walls)
        blocked = samples.reshape(size, m, size, m).any(axis=(1, 3))
        return OccupancyGrid(blocked, res, (x0, y0), name=f"{self.name}@({cx:.2f},{cy:.2f})")
