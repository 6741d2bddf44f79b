"""The footprint of an arm configuration as a `geometry_msgs/Polygon` and as Nav2's
`footprint` parameter (`"[[x, y], [x, y], ...]"`, metres in the base frame)."""

from __future__ import annotations

import math
import re

import numpy as np
import shapely

from npfield_wb.errors import InputError
from npfield_wb.footprint.robot import WholeBodyRobot


def footprint_points(
    robot: WholeBodyRobot,
    q,
    padding_m: float = 0.0,
    max_vertices: int | None = None,
    convex: bool = True,
) -> np.ndarray:
    """`(N, 2)` metres, counter-clockwise, not closed: the outline of the footprint of arm
    configuration `q (6,)`, grown by `padding_m`.

    `convex`: its convex hull (what Nav2's collision checks are fastest with); else the
    union of the pieces as it is. `max_vertices` (convex only): the hull is simplified to at
    most this many vertices and grown so that it still covers the footprint (a conservative
    outline, larger than the hull by up to the simplification's tolerance).

    Raises:
        InputError: a negative padding, fewer than 3 vertices asked for, `max_vertices`
            with `convex=False`, or a non-convex outline that is not one polygon.
    """
    if not (math.isfinite(padding_m) and padding_m >= 0):
        raise InputError(f"footprint padding must be a finite number >= 0 metres, got {padding_m}")
    if max_vertices is not None and max_vertices < 3:
        raise InputError(f"a footprint polygon needs at least 3 vertices, not {max_vertices}")
    if max_vertices is not None and not convex:
        raise InputError("simplifying to a vertex count needs the convex outline")
    outline = robot.footprint(robot.require_valid(q)).polygon
    if convex:
        outline = outline.convex_hull
    elif not isinstance(outline, shapely.Polygon):
        raise InputError("this footprint is not one polygon; use its convex outline")
    if padding_m > 0:
        outline = outline.buffer(padding_m, join_style="mitre")
    if max_vertices is not None:
        outline = _covering_polygon(outline, max_vertices)
    outline = outline.simplify(1e-9)  # drops repeated and collinear vertices only
    ring = shapely.geometry.polygon.orient(outline, 1.0).exterior.coords
    return np.asarray(ring)[:-1]


def _covering_polygon(hull: shapely.Polygon, max_vertices: int) -> shapely.Polygon:
    """A convex polygon of at most `max_vertices` vertices that covers the convex `hull`."""
    tol = 1e-3
    while True:
        grown = hull.simplify(tol).buffer(tol, join_style="mitre", mitre_limit=10.0).convex_hull
        if len(grown.exterior.coords) - 1 <= max_vertices and grown.covers(hull):
            return grown
        tol *= 1.5


def polygon_message(points: np.ndarray) -> dict:
    """A `geometry_msgs/Polygon`-shaped dict of `points (N, 2)` metres."""
    return {"points": [{"x": float(x), "y": float(y), "z": 0.0} for x, y in points]}


def nav2_footprint(points: np.ndarray, digits: int = 4) -> str:
    """Nav2's `footprint` parameter for `points (N, 2)` metres, each coordinate to `digits`
    decimals (0.1 mm by default; pad with `padding_m` for a margin)."""
    return "[" + ", ".join(f"[{x:.{digits}f}, {y:.{digits}f}]" for x, y in points) + "]"


_PAIR = re.compile(r"\[\s*([-+0-9.eE]+)\s*,\s*([-+0-9.eE]+)\s*\]")


def parse_nav2_footprint(text: str) -> np.ndarray:
    """`(N, 2)` metres from Nav2's `footprint` parameter syntax.

    Raises:
        InputError: text that is not a list of at least 3 `[x, y]` pairs.
    """
    body = text.strip()
    if not (body.startswith("[") and body.endswith("]")):
        raise InputError(f"a Nav2 footprint is a list of [x, y] pairs, got {text!r}")
    pairs = _PAIR.findall(body[1:-1])
    rest = _PAIR.sub("", body[1:-1]).replace(",", "").strip()
    if rest or len(pairs) < 3:
        raise InputError(f"a Nav2 footprint is a list of at least 3 [x, y] pairs, got {text!r}")
    try:
        return np.array([[float(x), float(y)] for x, y in pairs])
    except ValueError:
        raise InputError(f"a Nav2 footprint holds numbers, got {text!r}") from None
