"""One entry point for every map file format."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.map_server import load_map_server
from npfield_wb.maps.movingai import load_movingai_map

DEFAULT_RESOLUTION = 0.10
"""Metres per cell for formats that carry no resolution (MovingAI, plain arrays)."""


def load_numpy_map(path: str | Path, resolution: float | None = None) -> OccupancyGrid:
    """Read a `.npy` array (non-zero = occupied, row 0 = bottom) or an `.npz` written by
    :func:`save_numpy_map` (keys `occupied`, `resolution`, `origin`, optional `unknown`)."""
    path = Path(path)
    try:
        loaded = np.load(path, allow_pickle=False)
    except FileNotFoundError:
        raise InputError(f"{path}: no such map file") from None
    except (ValueError, OSError, EOFError) as exc:  # EOFError: an empty or cut-off file
        raise InputError(f"{path}: not a numpy file ({exc})") from None
    if isinstance(loaded, np.ndarray):
        if loaded.ndim != 2:
            raise InputError(f"{path}: expected a 2D array, got shape {loaded.shape}")
        occupied = _numeric_cells(loaded, path, "the array")
        return OccupancyGrid(occupied != 0, resolution or DEFAULT_RESOLUTION, name=path.name)
    with loaded:
        if "occupied" not in loaded:
            raise InputError(f"{path}: missing array 'occupied'")
        occupied = loaded["occupied"]
        if occupied.ndim != 2:
            raise InputError(f"{path}: 'occupied' must be 2D, got shape {occupied.shape}")
        occupied = _numeric_cells(occupied, path, "'occupied'")
        try:
            stored = float(loaded["resolution"]) if "resolution" in loaded else None
            origin = tuple(float(v) for v in loaded["origin"]) if "origin" in loaded else (0, 0)
        except (TypeError, ValueError):
            raise InputError(f"{path}: 'resolution' and 'origin' must be numbers") from None
        if stored is not None and not (np.isfinite(stored) and stored > 0):
            raise InputError(f"{path}: 'resolution' must be a positive number, got {stored}")
        res = resolution or stored
        unknown = loaded["unknown"] if "unknown" in loaded else None
        return OccupancyGrid(
            occupied != 0, res or DEFAULT_RESOLUTION, origin, unknown=unknown, name=path.name
        )


def _numeric_cells(cells: np.ndarray, path: Path, what: str) -> np.ndarray:
    # Non-zero means occupied: that needs numbers (or booleans), and NaN is neither.
    if not (np.issubdtype(cells.dtype, np.number) or cells.dtype == bool):
        raise InputError(f"{path}: {what} must hold numbers, not {cells.dtype}")
    if np.issubdtype(cells.dtype, np.floating) and not np.isfinite(cells).all():
        raise InputError(f"{path}: {what} holds NaN or infinite cells")
    return cells


def save_numpy_map(grid: OccupancyGrid, path: str | Path) -> Path:
    """Write a grid as `.npz` (readable by :func:`load_numpy_map`)."""
    path = Path(path)
    arrays = {"occupied": grid.occupied, "resolution": grid.resolution, "origin": grid.origin}
    if grid.unknown is not None:
        arrays["unknown"] = grid.unknown
    np.savez_compressed(path, **arrays)
    return path


def load_map(
    path: str | Path, resolution: float | None = None, unknown_is_obstacle: bool = True
) -> OccupancyGrid:
    """Load a map by its file extension.

    Args:
        path: `.map` (MovingAI), `.yaml`/`.yml` (map_server), `.npy`/`.npz` (numpy).
        resolution: metres per cell for formats without one (default 0.10); map_server maps
            keep their own.
        unknown_is_obstacle: for map_server maps, whether unknown cells block.
    """
    path = Path(path)
    if resolution is not None and not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"{path}: the resolution must be a positive number, got {resolution}")
    if path.is_dir():
        raise InputError(f"{path} is a directory, not a map file")
    suffix = path.suffix.lower()
    if suffix == ".map":
        return load_movingai_map(path, resolution or DEFAULT_RESOLUTION)
    if suffix in (".yaml", ".yml"):
        if resolution is not None:
            raise InputError(f"{path}: a map_server map carries its own resolution")
        return load_map_server(path, unknown_is_obstacle)
    if suffix in (".npy", ".npz"):
        return load_numpy_map(path, resolution)
    raise InputError(f"{path}: unknown map format '{suffix}' (use .map, .yaml, .npy or .npz)")
