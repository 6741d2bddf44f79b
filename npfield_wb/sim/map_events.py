"""Map changes during a run: boxes of cells that appear (a person steps in, a door closes) or
vanish (a door opens), each at a time of the run."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from npfield_wb.csv_files import read_numeric_csv
from npfield_wb.errors import InputError
from npfield_wb.maps.grid import OccupancyGrid

ACTIONS = ("appear", "vanish")
COLUMNS = ("t", "appear", "x0", "y0", "x1", "y1")


@dataclass(frozen=True)
class MapEvent:
    """The cells of a box that become occupied (`appear`) or free at `time_s`.

    Attributes:
        time_s: simulated seconds from the start of the run.
        box: `(x0, y0, x1, y1)` world metres; every cell the box overlaps changes (a box
            inside one cell is that cell).
        appear: True: the cells become occupied; False: free.
    """

    time_s: float
    box: tuple[float, float, float, float]
    appear: bool = True

    def __post_init__(self):
        box = tuple(float(v) for v in self.box)
        if not (math.isfinite(self.time_s) and self.time_s >= 0):
            raise InputError(f"map event time must be >= 0 s, got {self.time_s}")
        if len(box) != 4 or not all(math.isfinite(v) for v in box):
            raise InputError(f"map event box must be four finite numbers, got {self.box}")
        if box[2] < box[0] or box[3] < box[1]:
            raise InputError(f"map event box {box} must have x0 <= x1 and y0 <= y1")
        object.__setattr__(self, "box", box)

    def cells(self, grid: OccupancyGrid) -> tuple[slice, slice]:
        """The rows and columns of `grid` the box overlaps (clipped to the map)."""
        x0, y0, x1, y1 = self.box
        (r0, r1), (c0, c1) = grid.cell_of(np.array([[x0, y0], [x1, y1]]))
        rows = slice(max(0, int(r0)), min(grid.height, int(r1) + 1))
        cols = slice(max(0, int(c0)), min(grid.width, int(c1) + 1))
        return rows, cols


def applied(grid: OccupancyGrid, events) -> OccupancyGrid:
    """A new map: `grid` with `events` applied in order (their times are not looked at)."""
    occupied = grid.occupied.copy()
    unknown = None if grid.unknown is None else grid.unknown.copy()
    for event in events:
        rows, cols = event.cells(grid)
        occupied[rows, cols] = event.appear
        if unknown is not None:
            unknown[rows, cols] = False
    return dataclasses.replace(grid, occupied=occupied, unknown=unknown)


def read_map_events(path: str | Path) -> list[MapEvent]:
    """Map events from a CSV file with the header `t,appear,x0,y0,x1,y1`: one row per box,
    `appear` 1 (the cells become occupied) or 0 (free). Sorted by time."""
    _, data = read_numeric_csv(path, "map event file", columns=COLUMNS)
    events = []
    for k, (t, appear, *box) in enumerate(data):
        if appear not in (0.0, 1.0):
            raise InputError(f"map event file {path}: row {k + 1}: appear must be 0 or 1")
        events.append(MapEvent(float(t), tuple(box), bool(appear)))
    return sorted(events, key=lambda e: e.time_s)
