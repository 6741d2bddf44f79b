"""The robot's footprint on the ground: a union of convex polygons in the base frame."""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property, lru_cache

import numpy as np
import shapely

from npfield_wb.errors import InputError
from npfield_wb.footprint.convex import is_axis_aligned_rectangle
from npfield_wb.se2 import transform_points

MANY_PIECES = 32  # beyond this many arm pieces, an image is rasterised from their union


RASTERS = ("centre", "overlap")
"""How a footprint image marks a cell: `centre`, when the cell's centre lies in a piece (the
shipped model's); `overlap`, when any piece overlaps the cell (conservative: a thin link that
covers no cell centre still shows)."""


MAX_IMAGE_CELLS = 8192
"""The largest footprint image, cells per side (64 M cells; the paper's images have 50 or
256)."""


def rasterize_convex(pieces, resolution: float, size: int, raster: str = "centre") -> np.ndarray:
    """Cells of a centred `size x size` grid that the convex polygons mark (`RASTERS`): whose
    centres lie in one of them, or (`overlap`) that one of them overlaps or touches.

    Args:
        pieces: iterable of counter-clockwise convex polygons, each `(K, 2)` metres.
        resolution: metres per cell.
        size: cells per side.
        raster: `centre` or `overlap`.

    Returns:
        `(size, size) bool`; row 0 is the bottom row (smallest y), column 0 the leftmost, and
        cell `(i, j)` has its centre at `((j - size / 2 + 0.5) * res, (i - size / 2 + 0.5) * res)`.
    """
    if not (np.isfinite(resolution) and resolution > 0) or int(size) != size or size <= 0:
        raise InputError(
            f"an image needs a positive resolution and cell count, got {resolution} m, {size}"
        )
    if size > MAX_IMAGE_CELLS:
        raise InputError(f"an image of {size} cells per side is more than {MAX_IMAGE_CELLS}")
    if raster not in RASTERS:
        raise InputError(f"unknown footprint raster '{raster}' (known: {', '.join(RASTERS)})")
    image = np.zeros((size, size), dtype=bool)
    half = size / 2.0
    for ring in pieces:
        if len(ring) < 3:
            continue
        # Only the cells inside the piece's bounding box can be covered by it.
        lo = np.floor(ring.min(axis=0) / resolution + half).astype(int).clip(0, size)
        hi = np.ceil(ring.max(axis=0) / resolution + half).astype(int).clip(0, size)
        if hi[0] <= lo[0] or hi[1] <= lo[1]:
            continue
        px = (np.arange(lo[0], hi[0]) - half + 0.5) * resolution
        py = (np.arange(lo[1], hi[1]) - half + 0.5) * resolution
        edge = np.roll(ring, -1, axis=0) - ring
        # Inside a counter-clockwise polygon: left of (or on) every edge.
        cross = edge[:, 0, None, None] * (py[None, :, None] - ring[:, 1, None, None]) - edge[
            :, 1, None, None
        ] * (px[None, None, :] - ring[:, 0, None, None])
        if raster == "overlap":
            # Separating axes: a cell (in the piece's bounding box) misses a convex piece only
            # when all its corners lie right of one edge; its farthest corner to the left
            # lies this much beyond its centre.
            cross = cross + (np.abs(edge[:, 0]) + np.abs(edge[:, 1]))[:, None, None] * (
                resolution / 2
            )
        image[lo[1] : hi[1], lo[0] : hi[0]] |= np.all(cross >= 0.0, axis=0)
    return image


@dataclass(frozen=True, eq=False)
class BaseOutline:
    """The part of the footprint that does not depend on the arm (chassis, wheels, bumpers).

    Computed once per robot; its union and images are cached, since every footprint reuses them.

    Attributes:
        pieces: convex polygons, each `(K, 2) float64` metres in the base frame, counter-clockwise.
    """

    pieces: tuple[np.ndarray, ...]

    @cached_property
    def polygon(self) -> shapely.Polygon | shapely.MultiPolygon:
        return shapely.union_all([shapely.Polygon(p) for p in self.pieces if len(p) >= 3])

    @cached_property
    def bbox(self) -> np.ndarray:
        """`(4,)` metres, `[xmin, ymin, xmax, ymax]`."""
        points = np.concatenate(self.pieces)
        return np.concatenate([points.min(axis=0), points.max(axis=0)])

    @cached_property
    def _rectangles(self) -> np.ndarray:
        """`(R, 4)` bounding boxes of the pieces that are axis-aligned rectangles."""
        boxes = [
            np.concatenate([ring.min(axis=0), ring.max(axis=0)])
            for ring in self.pieces
            if is_axis_aligned_rectangle(ring)
        ]
        return np.array(boxes).reshape(-1, 4)

    def covers(self, ring: np.ndarray) -> bool:
        """True when the polygon `(K, 2)` lies inside one of the base's rectangles."""
        lo, hi = ring.min(axis=0), ring.max(axis=0)
        boxes = self._rectangles
        inside = (boxes[:, 0] <= lo[0]) & (boxes[:, 1] <= lo[1])
        inside &= (boxes[:, 2] >= hi[0]) & (boxes[:, 3] >= hi[1])
        return bool(inside.any())

    @lru_cache(maxsize=8)  # noqa: B019 - the outline lives as long as its robot
    def image(self, resolution: float, size: int, raster: str = "centre") -> np.ndarray:
        image = rasterize_convex(self.pieces, resolution, size, raster)
        image.setflags(write=False)
        return image


@dataclass(frozen=True, eq=False)
class Footprint:
    """Ground projection of the robot for one arm configuration.

    The footprint is the union of per-piece convex polygons, so an outstretched arm stays a thin
    protrusion instead of being swallowed by one hull around the whole robot. Coordinates are in
    the base frame: x forward, y left, origin on the ground under the chassis centre.

    Attributes:
        q: `(6,) float64`, radians, the arm configuration it came from.
        arm_pieces: convex polygons of the arm's links, each `(K, 2) float64` metres,
            counter-clockwise.
        base: the arm-independent outline of the mobile base.
    """

    q: np.ndarray
    arm_pieces: tuple[np.ndarray, ...]
    base: BaseOutline = field(repr=False)

    @property
    def pieces(self) -> tuple[np.ndarray, ...]:
        """All convex polygons, base first, each `(K, 2)` metres."""
        return self.base.pieces + self.arm_pieces

    @cached_property
    def _protruding(self) -> list[np.ndarray]:
        # Arm pieces inside the chassis change neither the union nor the image.
        return [p for p in self.arm_pieces if len(p) >= 3 and not self.base.covers(p)]

    @cached_property
    def polygon(self) -> shapely.Polygon | shapely.MultiPolygon:
        """The union of all pieces (non-convex in general)."""
        arm = [shapely.Polygon(p) for p in self._protruding]
        return shapely.union_all([self.base.polygon, *arm]) if arm else self.base.polygon

    @property
    def area_m2(self) -> float:
        """Area of the footprint, square metres."""
        return float(self.polygon.area)

    @cached_property
    def bbox(self) -> np.ndarray:
        """`(4,)` metres, `[xmin, ymin, xmax, ymax]` in the base frame."""
        points = np.concatenate(self.pieces)
        return np.concatenate([points.min(axis=0), points.max(axis=0)])

    @property
    def reach_beyond_chassis(self) -> dict[str, float]:
        """How far (metres, >= 0) the footprint sticks out of the base's bounding box, per side."""
        xmin, ymin, xmax, ymax = self.bbox
        cxmin, cymin, cxmax, cymax = self.base.bbox
        return {
            "front": max(0.0, float(xmax - cxmax)),
            "rear": max(0.0, float(cxmin - xmin)),
            "left": max(0.0, float(ymax - cymax)),
            "right": max(0.0, float(cymin - ymin)),
        }

    @property
    def radius_m(self) -> float:
        """Largest distance (metres) of any footprint point from the base origin."""
        return float(max(np.hypot(p[:, 0], p[:, 1]).max() for p in self.pieces))

    def rings(self) -> list[list[list[float]]]:
        """Exterior and interior rings of the union as closed `[[x, y], ...]` lists."""
        rings = []
        for geom in getattr(self.polygon, "geoms", [self.polygon]):
            rings.append(np.asarray(geom.exterior.coords).tolist())
            rings.extend(np.asarray(r.coords).tolist() for r in geom.interiors)
        return rings

    def image(self, resolution: float = 0.10, size: int = 50, raster: str = "centre") -> np.ndarray:
        """Rasterise into a square image centred on the base origin (see `rasterize_convex`).

        A cell is occupied when its centre lies inside the footprint (`raster="centre"`) or
        when the footprint overlaps it (`overlap`, see `RASTERS`).

        Args:
            resolution: metres per cell (paper: 0.10 or 0.02).
            size: cells per side (paper: 50 or 256).
            raster: `centre` or `overlap`.

        Returns:
            `(size, size) bool`, row 0 at the bottom (smallest y).
        """
        if len(self._protruding) <= MANY_PIECES:
            arm = rasterize_convex(self._protruding, resolution, size, raster)
        else:
            # A swept footprint: its union tested at once beats a pass per piece.
            centres = (np.arange(int(size)) - size / 2.0 + 0.5) * resolution
            x, y = np.meshgrid(centres, centres)
            if raster == "overlap":
                h = resolution / 2
                cells = shapely.box(x - h, y - h, x + h, y + h)
                arm = shapely.intersects(cells, self.polygon)
            else:
                arm = shapely.intersects_xy(self.polygon, x, y)
        return self.base.image(float(resolution), int(size), raster) | arm

    def cells(self, resolution: float = 0.10, size: int = 50) -> list[list[int]]:
        """Occupied cells of :meth:`image` as `[row, col]` pairs."""
        return np.argwhere(self.image(resolution, size)).tolist()

    def placed(self, x: float, y: float, theta: float) -> list[np.ndarray]:
        """All pieces placed at base pose `(x, y, theta)` in the world, each `(K, 2)` metres."""
        return [transform_points(p, (x, y, theta)) for p in self.pieces]


def swept_footprint(footprints: list[Footprint]) -> Footprint:
    """The union of footprints of one base (an arm that may have any of their configurations):
    all their pieces, `q` the first's."""
    first = footprints[0]
    pieces = tuple(p for f in footprints for p in f.arm_pieces)
    return Footprint(first.q, pieces, first.base)
