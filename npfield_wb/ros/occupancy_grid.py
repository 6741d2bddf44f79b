"""`nav_msgs/OccupancyGrid`-shaped messages to and from `OccupancyGrid`.

The message: `info.width`, `info.height` (cells), `info.resolution` (metres per cell),
`info.origin` (a pose: `position.x, .y`, `orientation` a quaternion; the lower-left corner of
cell (0, 0)), and `data`, row-major from that cell, rows along +y: -1 unknown, 0-100 the
occupancy in percent. A cell is occupied at `occupied_thresh` (as a fraction) or more, free at
`free_thresh` or less, unknown in between, as Nav2's map_server reads an image.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.maps.grid import OccupancyGrid


def field_of(message, name: str):
    """A message field by attribute (rclpy) or by key (dict).

    Raises:
        InputError: the message has no such field.
    """
    if isinstance(message, Mapping):
        if name in message:
            return message[name]
    elif hasattr(message, name):
        return getattr(message, name)
    raise InputError(f"message has no field '{name}'")


def grid_from_message(
    message,
    occupied_thresh: float = 0.65,
    free_thresh: float = 0.25,
    unknown_is_obstacle: bool = True,
    name: str = "",
) -> OccupancyGrid:
    """The `OccupancyGrid` of an OccupancyGrid-shaped message (module docstring).

    Raises:
        InputError: a missing field, a size that does not match `data`, a value outside
            -1..100, thresholds out of order, or a rotated origin (not supported).
    """
    if not 0 <= free_thresh <= occupied_thresh <= 1:
        raise InputError(
            f"thresholds must satisfy 0 <= free_thresh <= occupied_thresh <= 1, got "
            f"{free_thresh} and {occupied_thresh}"
        )
    info = field_of(message, "info")
    width, height = int(field_of(info, "width")), int(field_of(info, "height"))
    resolution = float(field_of(info, "resolution"))
    origin = field_of(info, "origin")
    position, orientation = field_of(origin, "position"), field_of(origin, "orientation")
    x, y = float(field_of(position, "x")), float(field_of(position, "y"))
    qx, qy, qz, qw = (float(field_of(orientation, k)) for k in ("x", "y", "z", "w"))
    yaw = math.atan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy * qy + qz * qz))
    if abs(qx) > 1e-9 or abs(qy) > 1e-9 or abs(yaw) > 1e-9:
        raise InputError("occupancy grid: a rotated or tilted origin is not supported")
    raw = np.asarray(field_of(message, "data")).ravel()
    # Checked before the cast: int16 would wrap 65536 to 0 (free), and NaN has no integer.
    if raw.size and (
        not np.issubdtype(raw.dtype, np.number)
        or not np.isfinite(raw).all()
        or raw.min() < -1
        or raw.max() > 100
        or (np.issubdtype(raw.dtype, np.inexact) and not (raw == np.round(raw)).all())
    ):
        raise InputError("occupancy grid: data values must be -1 (unknown) or 0 to 100")
    data = raw.astype(np.int16)
    if width <= 0 or height <= 0 or data.size != width * height:
        raise InputError(
            f"occupancy grid: {width} x {height} cells need {width * height} values, "
            f"data has {data.size}"
        )
    cells = data.reshape(height, width)
    known = cells >= 0
    occupied = known & (cells >= occupied_thresh * 100.0)
    free = known & (cells <= free_thresh * 100.0)
    return OccupancyGrid(
        occupied,
        resolution,
        (x, y),
        unknown=~occupied & ~free,
        unknown_is_obstacle=unknown_is_obstacle,
        name=name,
    )


def message_from_grid(grid: OccupancyGrid, frame_id: str = "map") -> dict:
    """An OccupancyGrid-shaped dict of `grid`: occupied 100, free 0, unknown -1."""
    height, width = grid.occupied.shape
    data = np.zeros((height, width), dtype=np.int8)
    if grid.unknown is not None:
        data[grid.unknown] = -1
    data[grid.occupied] = 100
    return {
        "header": {"frame_id": frame_id},
        "info": {
            "width": width,
            "height": height,
            "resolution": float(grid.resolution),
            "origin": {
                "position": {"x": float(grid.origin[0]), "y": float(grid.origin[1]), "z": 0.0},
                "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0},
            },
        },
        "data": data.ravel().tolist(),
    }
