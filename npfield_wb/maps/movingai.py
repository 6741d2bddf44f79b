"""MovingAI 2D grid benchmark files: `.map` grids and `.scen` scenario lists."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.files import read_text
from npfield_wb.maps.grid import OccupancyGrid

FREE_CHARACTERS = frozenset(".G")
"""Passable terrain; every other character is blocked."""


def _read_lines(path: Path) -> list[str]:
    return read_text(path, "map file").splitlines()


def load_movingai_map(path: str | Path, resolution: float = 0.10) -> OccupancyGrid:
    """Read a MovingAI `.map` file.

    The format is `type octile`, `height H`, `width W`, `map`, then H rows of W characters,
    the first printed row being the top of the world; it is flipped so that row 0 is the bottom.

    Args:
        path: the `.map` file.
        resolution: metres per cell (the format carries none).

    Raises:
        InputError: a bad header, a row of the wrong length, or the wrong number of rows (the
            message names the file and line).
    """
    path = Path(path)
    lines = [line.rstrip("\r") for line in _read_lines(path)]
    header: dict[str, str] = {}
    expected = ("type", "height", "width")
    k = 0
    for key in expected:
        if k >= len(lines) or len(lines[k].split()) != 2 or lines[k].split()[0] != key:
            raise InputError(f"{path}:{k + 1}: expected '{key} <value>' in the header")
        header[key] = lines[k].split()[1]
        k += 1
    if k >= len(lines) or lines[k].strip() != "map":
        raise InputError(f"{path}:{k + 1}: expected the line 'map' after the header")
    k += 1
    try:
        height, width = int(header["height"]), int(header["width"])
    except ValueError:
        raise InputError(f"{path}: height and width must be integers") from None
    if height <= 0 or width <= 0:
        raise InputError(f"{path}: height and width must be positive")
    rows = lines[k:]
    while rows and rows[-1] == "":
        rows.pop()
    if len(rows) != height:
        raise InputError(f"{path}: header says height {height}, found {len(rows)} map rows")
    for i, row in enumerate(rows):
        if len(row) != width:
            raise InputError(
                f"{path}:{k + i + 1}: map row has {len(row)} characters, header says width {width}"
            )
    # One code point per cell: any character other than the free ones blocks, even a non-ASCII one.
    chars = np.frombuffer("".join(rows).encode("utf-32-le"), dtype=np.uint32)
    free = np.isin(chars, [ord(ch) for ch in FREE_CHARACTERS]).reshape(height, width)
    return OccupancyGrid(np.flipud(~free), resolution, (0.0, 0.0), name=path.name)


@dataclass(frozen=True)
class MovingAIScenario:
    """One line of a `.scen` file, in MovingAI cell coordinates (x = column, y = row from top).

    Attributes:
        bucket: difficulty bucket.
        map_name: the `.map` file it refers to.
        width, height: map size in cells.
        start, goal: `(x, y)` cells, y counted from the top row.
        optimal_length: octile path length in cells.
    """

    bucket: int
    map_name: str
    width: int
    height: int
    start: tuple[int, int]
    goal: tuple[int, int]
    optimal_length: float

    def world(self, resolution: float) -> tuple[np.ndarray, np.ndarray]:
        """Start and goal as world points `(2,)` metres (cell centres, y up)."""

        def to_world(cell):
            x, y = cell
            return np.array([(x + 0.5) * resolution, (self.height - y - 0.5) * resolution])

        return to_world(self.start), to_world(self.goal)


def load_movingai_scenarios(path: str | Path) -> list[MovingAIScenario]:
    """Read a MovingAI `.scen` file (`version 1` or `version 1.0`, then 9 fields a line)."""
    path = Path(path)
    lines = _read_lines(path)
    if not lines or lines[0].split()[:1] != ["version"]:
        raise InputError(f"{path}:1: expected 'version <n>' as the first line")
    scenarios = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split("\t") if "\t" in line else line.split()
        if len(fields) != 9:
            raise InputError(f"{path}:{number}: expected 9 fields, found {len(fields)}")
        try:
            bucket, width, height, sx, sy, gx, gy = (int(fields[i]) for i in (0, 2, 3, 4, 5, 6, 7))
            optimal = float(fields[8])
        except ValueError:
            raise InputError(f"{path}:{number}: non-numeric field") from None
        scenarios.append(
            MovingAIScenario(bucket, fields[1], width, height, (sx, sy), (gx, gy), optimal)
        )
    return scenarios
