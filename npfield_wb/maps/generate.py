"""Generated maps with narrow passages: city blocks and corridors (the embedded default), the
same layouts turned to a random angle, and cluttered ground with curved and one-cell walls."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, replace

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.maps.grid import OccupancyGrid

MAP_KINDS = ("city", "corridors", "rotated", "cluttered")
"""`city` and `corridors` are axis-aligned; `rotated` and `cluttered` carry what real maps
(MovingAI cities, SLAM maps) have and those lack: diagonal walls, curves, one-cell walls,
clutter and ragged borders, so that no real map is needed for training."""


MAX_GENERATED_CELLS = 100_000_000
"""The largest generated map (cells): 100 M cells is 100 MB as a mask, and several times that
for its signed distance."""


@dataclass(frozen=True)
class MapGeneratorConfig:
    """Settings of the map generator.

    Attributes:
        kind: `city` (blocks between streets, some streets narrow, poles), `corridors`
            (rooms split by walls with doorways), `rotated` (a city or corridors layout turned
            by 10-80 degrees and rasterised again, so its walls run diagonally with stepped
            edges, some one cell thin) or `cluttered` (curved walls, one-cell walls at any
            angle, small blobs of clutter, and a ragged border as a SLAM map's unknown edge).
        size_m: `(width, height)` metres.
        resolution: metres per cell.
        narrow_m: `(min, max)` metres, width of narrow passages (the Husky is 0.69 m wide).
        wide_m: `(min, max)` metres, width of ordinary streets and corridors.
        wall_m: wall thickness for `corridors`, metres.
        poles: number of small obstacles scattered on free ground.
    """

    kind: str = "city"
    size_m: tuple[float, float] = (20.0, 20.0)
    resolution: float = 0.10
    narrow_m: tuple[float, float] = (0.9, 1.3)
    wide_m: tuple[float, float] = (1.6, 3.0)
    wall_m: float = 0.2
    poles: int = 12

    def __post_init__(self):
        if self.kind not in MAP_KINDS:
            raise InputError(f"unknown map kind '{self.kind}' (known: {', '.join(MAP_KINDS)})")
        if not all(math.isfinite(v) for v in (*self.size_m, self.resolution)):
            raise InputError(
                f"generated map size {self.size_m} m and resolution {self.resolution} m must "
                "be finite"
            )
        if min(self.size_m) < 4.0:
            raise InputError("generated maps must be at least 4 m on a side")
        if not self.resolution > 0:
            raise InputError(f"generated map resolution must be positive, got {self.resolution}")
        cells = math.prod(_cells(v, self.resolution) for v in self.size_m)
        if cells > MAX_GENERATED_CELLS:
            raise InputError(
                f"a generated map of {self.size_m[0]:g} x {self.size_m[1]:g} m at "
                f"{self.resolution:g} m would have {cells:.3g} cells, more than "
                f"{MAX_GENERATED_CELLS:.0e}"
            )


def _cells(metres: float, resolution: float) -> int:
    return max(1, round(metres / resolution))


def _city(config: MapGeneratorConfig, rng: np.random.Generator, shape) -> np.ndarray:
    height, width = shape
    res = config.resolution
    occupied = np.zeros(shape, dtype=bool)

    def cuts(length: int) -> list[tuple[int, int]]:
        # Alternate blocks and streets along one axis; returns (start, end) of blocks.
        blocks, pos = [], _cells(rng.uniform(*config.wide_m), res)
        while True:
            block = _cells(rng.uniform(2.0, 5.5), res)
            if pos + block >= length - 1:
                break
            blocks.append((pos, pos + block))
            street = config.narrow_m if rng.random() < 0.35 else config.wide_m
            pos += block + _cells(rng.uniform(*street), res)
        return blocks

    for r0, r1 in cuts(height):
        for c0, c1 in cuts(width):
            if rng.random() < 0.12:
                continue  # an open square
            occupied[r0:r1, c0:c1] = True
            if rng.random() < 0.3:  # a narrow alley through the block
                w = _cells(rng.uniform(*config.narrow_m), res)
                if rng.random() < 0.5 and c1 - c0 > w + 4:
                    c = rng.integers(c0 + 2, c1 - w - 1)
                    occupied[r0:r1, c : c + w] = False
                elif r1 - r0 > w + 4:
                    r = rng.integers(r0 + 2, r1 - w - 1)
                    occupied[r : r + w, c0:c1] = False
    return occupied


def _partition(length: int, lo: int, hi: int, rng: np.random.Generator) -> list[int]:
    """Interior cut positions splitting `length` cells into parts of `lo..hi` cells."""
    cuts, pos = [], 0
    while length - pos > hi:
        pos += int(rng.integers(lo, hi + 1))
        if length - pos < lo:
            break
        cuts.append(pos)
    return cuts


def _corridors(config: MapGeneratorConfig, rng: np.random.Generator, shape) -> np.ndarray:
    # Rooms on an irregular grid; each wall between two rooms has one doorway (mostly narrow),
    # and a few walls are left out to make halls.
    res = config.resolution
    height, width = shape
    occupied = np.zeros(shape, dtype=bool)
    wall = _cells(config.wall_m, res)
    lo, hi = _cells(3.0, res), _cells(6.0, res)
    row_cuts, col_cuts = _partition(height, lo, hi, rng), _partition(width, lo, hi, rng)
    row_edges, col_edges = [0, *row_cuts, height], [0, *col_cuts, width]

    def door_width() -> int:
        return _cells(rng.uniform(*(config.narrow_m if rng.random() < 0.6 else config.wide_m)), res)

    for cut in col_cuts:  # vertical walls, one segment per room row
        for r0, r1 in itertools.pairwise(row_edges):
            if rng.random() < 0.15:
                continue
            occupied[r0:r1, cut : cut + wall] = True
            door = min(door_width(), r1 - r0 - 2 * wall)
            start = int(rng.integers(r0 + wall, r1 - wall - door + 1))
            occupied[start : start + door, cut : cut + wall] = False
    for cut in row_cuts:  # horizontal walls, one segment per room column
        for c0, c1 in itertools.pairwise(col_edges):
            if rng.random() < 0.15:
                continue
            occupied[cut : cut + wall, c0:c1] = True
            door = min(door_width(), c1 - c0 - 2 * wall)
            start = int(rng.integers(c0 + wall, c1 - wall - door + 1))
            occupied[cut : cut + wall, start : start + door] = False
    return occupied


def generate_map(seed: int, config: MapGeneratorConfig | None = None) -> OccupancyGrid:
    """Generate a map; the same seed and config give the same map.

    The map is closed by a wall along its border, so nothing leads off its edge.

    Args:
        seed: random seed.
        config: generator settings (default: a 20 x 20 m city at 0.10 m).
    """
    config = config or MapGeneratorConfig()
    if not (int(seed) == seed and seed >= 0):
        raise InputError(f"map seed must be a non-negative integer, got {seed}")
    rng = np.random.default_rng(seed)
    res = config.resolution
    shape = (_cells(config.size_m[1], res), _cells(config.size_m[0], res))
    make = {"city": _city, "corridors": _corridors, "rotated": _rotated, "cluttered": _cluttered}
    occupied = make[config.kind](config, rng, shape)
    free_rows, free_cols = np.nonzero(~occupied)
    for _ in range(config.poles if len(free_rows) else 0):
        k = rng.integers(len(free_rows))
        side = _cells(rng.uniform(0.2, 0.5), res)
        occupied[free_rows[k] : free_rows[k] + side, free_cols[k] : free_cols[k] + side] = True
    border = _cells(config.wall_m, res)
    occupied[:border, :] = occupied[-border:, :] = True
    occupied[:, :border] = occupied[:, -border:] = True
    return OccupancyGrid(occupied, res, (0.0, 0.0), name=f"{config.kind}-{seed}")


def _rotated(config: MapGeneratorConfig, rng: np.random.Generator, shape) -> np.ndarray:
    # An axis-aligned layout large enough to cover the map at any angle, sampled at the map's
    # cell centres turned about the centre; walls are sometimes one cell thin.
    height, width = shape
    side = int(np.ceil(np.hypot(height, width))) + 2
    base = _city if rng.random() < 0.5 else _corridors
    thin = replace(config, wall_m=config.resolution) if rng.random() < 0.4 else config
    layout = base(thin, rng, (side, side))
    angle = np.radians(rng.uniform(10.0, 80.0)) * rng.choice([-1.0, 1.0])
    rows, cols = np.mgrid[0:height, 0:width]
    y, x = rows - (height - 1) / 2, cols - (width - 1) / 2
    c, s = np.cos(angle), np.sin(angle)
    src_c = np.round(c * x - s * y + (side - 1) / 2).astype(int).clip(0, side - 1)
    src_r = np.round(s * x + c * y + (side - 1) / 2).astype(int).clip(0, side - 1)
    return layout[src_r, src_c]


def _cluttered(config: MapGeneratorConfig, rng: np.random.Generator, shape) -> np.ndarray:
    height, width = shape
    res = config.resolution
    rows, cols = np.mgrid[0:height, 0:width]
    x, y = (cols + 0.5) * res, (rows + 0.5) * res
    occupied = np.zeros(shape, dtype=bool)
    w_m, h_m = width * res, height * res
    for _ in range(int(rng.integers(3, 7))):  # curved walls: arcs of circles, 1-2 cells thick
        cx, cy = rng.uniform(0, w_m), rng.uniform(0, h_m)
        radius = rng.uniform(1.5, 5.0)
        thick = rng.choice([1, 2]) * res
        start = rng.uniform(-np.pi, np.pi)
        span = rng.uniform(np.pi / 3, 1.6 * np.pi)
        r = np.hypot(x - cx, y - cy)
        a = np.mod(np.arctan2(y - cy, x - cx) - start, 2 * np.pi)
        occupied |= (np.abs(r - radius) <= thick / 2) & (a <= span)
    for _ in range(int(rng.integers(4, 9))):  # one-cell walls at any angle
        p = rng.uniform([0, 0], [w_m, h_m])
        direction = rng.uniform(-np.pi, np.pi)
        length = rng.uniform(1.5, 6.0)
        ts = np.arange(0.0, length, res / 3)
        px = ((p[0] + ts * np.cos(direction)) / res).astype(int)
        py = ((p[1] + ts * np.sin(direction)) / res).astype(int)
        keep = (px >= 0) & (px < width) & (py >= 0) & (py < height)
        occupied[py[keep], px[keep]] = True
    for _ in range(int(rng.integers(15, 40))):  # clutter: small blobs of a few cells
        cx, cy = rng.uniform(0, w_m), rng.uniform(0, h_m)
        a, b = rng.uniform(0.05, 0.35, size=2)
        angle = rng.uniform(0, np.pi)
        u = (x - cx) * np.cos(angle) + (y - cy) * np.sin(angle)
        v = -(x - cx) * np.sin(angle) + (y - cy) * np.cos(angle)
        occupied |= (u / a) ** 2 + (v / b) ** 2 <= 1.0
    # A ragged border, as where a SLAM map's scans end: a band of random-walk depth.
    depth = np.cumsum(rng.integers(-1, 2, size=(4, max(height, width))), axis=1)
    depth = np.clip(depth - depth.min(axis=1, keepdims=True), 0, _cells(1.0, res))
    for k in range(width):
        occupied[: depth[0, k], k] = True
        occupied[height - depth[1, k] :, k] = True
    for k in range(height):
        occupied[k, : depth[2, k]] = True
        occupied[k, width - depth[3, k] :] = True
    return occupied
