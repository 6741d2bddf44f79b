"""ROS / Nav2 map_server maps: a YAML description and a PGM/PNG image."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml
from PIL import Image, UnidentifiedImageError

from npfield_wb.errors import InputError
from npfield_wb.files import read_text
from npfield_wb.maps.grid import OccupancyGrid

_REQUIRED = ("image", "resolution", "origin")
_KNOWN = (*_REQUIRED, "negate", "occupied_thresh", "free_thresh", "mode")


def occupancy_from_pixels(
    shade: np.ndarray,
    negate: bool,
    occupied_thresh: float,
    free_thresh: float,
    mode: str = "trinary",
) -> tuple[np.ndarray, np.ndarray]:
    """Classify grey levels as Nav2's map_server does.

    `p = (255 - v) / 255` (or `v / 255` when `negate`); `p >= occupied_thresh` is occupied,
    `p <= free_thresh` is free, anything between is unknown. In `raw` mode the pixel value is the
    occupancy in percent (`255` unknown).

    Args:
        shade: `(H, W)` grey levels 0..255 (the mean of the colour channels).
        negate, occupied_thresh, free_thresh, mode: the YAML keys.

    Returns:
        `(occupied, unknown)`, both `(H, W) bool`, in image row order.
    """
    v = np.asarray(shade, dtype=float)
    if mode == "raw":
        unknown = v == 255
        occupied = ~unknown & (v >= occupied_thresh * 100.0)
        free = ~unknown & (v <= free_thresh * 100.0)
        return occupied, ~occupied & ~free
    p = v / 255.0 if negate else (255.0 - v) / 255.0
    occupied = p >= occupied_thresh
    free = p <= free_thresh
    return occupied, ~occupied & ~free


def load_map_server(path: str | Path, unknown_is_obstacle: bool = True) -> OccupancyGrid:
    """Read a map_server YAML file and the image it names.

    Colour pixels count as the mean of their R, G, B channels (alpha is ignored), as
    map_server does. The image is flipped so that its bottom row is row 0 at `origin`.

    Args:
        path: the YAML file.
        unknown_is_obstacle: whether unknown cells block the robot (default True).

    Raises:
        InputError: unreadable YAML, a missing or bad key, a missing or unreadable image, a
            rotated origin (the message names the file and the key).
    """
    path = Path(path)
    text = read_text(path, "map file", text="a YAML text file")
    try:
        meta = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(meta, dict):
        raise InputError(f"{path}: expected a YAML mapping of map_server keys")
    for key in _REQUIRED:
        if key not in meta:
            raise InputError(f"{path}: missing key '{key}'")
    unknown_keys = sorted(set(meta) - set(_KNOWN))
    if unknown_keys:
        raise InputError(f"{path}: unknown key '{unknown_keys[0]}' (known: {', '.join(_KNOWN)})")

    def number(key, default=None, value=None):
        value = meta.get(key, default) if value is None else value
        if isinstance(value, str):
            # PyYAML reads 5e-2 (no dot) as a string; map_server's yaml-cpp reads a number.
            try:
                value = float(value)
            except ValueError:
                pass
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value):
            raise InputError(f"{path}: key '{key}' must be a finite number, got {value!r}")
        return float(value)

    resolution = number("resolution")
    if resolution <= 0:
        raise InputError(f"{path}: key 'resolution' must be positive, got {resolution}")
    occupied_thresh = number("occupied_thresh", 0.65)
    free_thresh = number("free_thresh", 0.25)
    if not 0.0 <= free_thresh <= occupied_thresh <= 1.0:
        raise InputError(f"{path}: need 0 <= free_thresh <= occupied_thresh <= 1")
    negate = meta.get("negate", 0)
    if negate not in (0, 1, True, False):
        raise InputError(f"{path}: key 'negate' must be 0 or 1, got {negate!r}")
    mode = meta.get("mode", "trinary")
    if mode not in ("trinary", "scale", "raw"):
        raise InputError(f"{path}: key 'mode' must be trinary, scale or raw, got {mode!r}")
    origin = meta["origin"]
    if not (isinstance(origin, list) and len(origin) == 3):
        raise InputError(f"{path}: key 'origin' must be [x, y, yaw], got {origin!r}")
    origin = [number("origin", value=v) for v in origin]
    if abs(origin[2]) > 1e-9:
        raise InputError(
            f"{path}: key 'origin' has yaw {origin[2]}; rotated maps are not supported"
        )
    if not isinstance(meta["image"], str):
        raise InputError(f"{path}: key 'image' must be a file name")

    image_path = Path(meta["image"])
    if not image_path.is_absolute():
        image_path = path.parent / image_path
    try:
        with Image.open(image_path) as image:
            pixels = np.asarray(image)
    except FileNotFoundError:
        raise InputError(f"{path}: image '{meta['image']}' not found at {image_path}") from None
    except (UnidentifiedImageError, OSError) as exc:
        raise InputError(f"{path}: cannot read image {image_path}: {exc}") from None
    if pixels.dtype == bool:  # a 1-bit image: True is white
        pixels = pixels.astype(np.uint8) * 255
    if pixels.ndim == 3:
        shade = pixels[..., :3].astype(float).mean(axis=-1)
    elif pixels.ndim == 2:
        shade = pixels.astype(float)
    else:
        raise InputError(f"{path}: image {image_path} is not a 2D picture")
    if shade.max() > 255:  # 16-bit PGM
        shade = shade * (255.0 / 65535.0)
    occupied, unknown = occupancy_from_pixels(
        shade, bool(negate), occupied_thresh, free_thresh, mode
    )
    return OccupancyGrid(
        np.flipud(occupied),
        resolution,
        (float(origin[0]), float(origin[1])),
        unknown=np.flipud(unknown),
        unknown_is_obstacle=unknown_is_obstacle,
        name=path.name,
    )
