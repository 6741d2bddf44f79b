"""Moving a global path away from walls: an elastic band on the map's signed distance.

Theta* returns the shortest any-angle path, which touches the inflated obstacles at every
turning point. A robot whose footprint is longer than its inscribed circle (the UR5 reaching
forward) sweeps those corners while it turns, and in a doorway the shortest path runs along one
jamb. The band pushes each point of the resampled path up the signed-distance gradient until it
is `clearance_m` from the obstacles (or on the passage's medial axis, where the pushes from
both sides cancel) while a smoothing term keeps it short and its heading continuous.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import map_coordinates

from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.sdf import signed_distance_field
from npfield_wb.planning.path_metrics import resample
from npfield_wb.planning.theta_star import inflate, line_of_sight


@dataclass(frozen=True)
class PathCentringConfig:
    """Settings of the elastic band.

    Attributes:
        spacing_m: distance between the band's points, metres.
        clearance_m: wanted distance of the base centre from obstacles, metres; points
            nearer are pushed away (a passage narrower than twice this centres the path).
        iterations: relaxation sweeps.
        push: fraction of the missing clearance moved per sweep.
        max_step_m: largest push of a point per sweep, metres.
        smoothing: weight of the pull toward the neighbours' midpoint per sweep.
    """

    spacing_m: float = 0.1
    clearance_m: float = 1.0
    iterations: int = 150
    push: float = 0.3
    max_step_m: float = 0.03
    smoothing: float = 0.3


def _sample(field: np.ndarray, grid: OccupancyGrid, xy: np.ndarray) -> np.ndarray:
    # Cell centres sit at half-integer positions of the world / resolution.
    cols = (xy[:, 0] - grid.origin[0]) / grid.resolution - 0.5
    rows = (xy[:, 1] - grid.origin[1]) / grid.resolution - 0.5
    return map_coordinates(field, [rows, cols], order=1, mode="nearest")


def _free(blocked: np.ndarray, grid: OccupancyGrid, path: np.ndarray) -> bool:
    rows, cols = grid.cell_of(path)
    cells = list(zip(rows.tolist(), cols.tolist(), strict=True))
    return all(line_of_sight(blocked, a, b) for a, b in itertools.pairwise(cells))


def centre_path(
    grid: OccupancyGrid,
    path: np.ndarray,
    inflation_m: float,
    config: PathCentringConfig | None = None,
) -> np.ndarray:
    """The path `(K, 2)` metres, resampled and moved away from obstacles; `(M, 2)` metres.

    The ends stay where they are. No point moves into the map inflated by `inflation_m`, and
    when the band's polyline would cross it anywhere (a corner cut between two points) the
    resampled original is returned instead, so the result is never worse than the input.
    """
    config = config or PathCentringConfig()
    band = resample(path, config.spacing_m)
    if len(band) < 3:
        return band
    sdf = signed_distance_field(grid)
    sdf = np.where(np.isfinite(sdf), sdf, np.sign(sdf) * 1e3)
    grad_rows, grad_cols = np.gradient(sdf, grid.resolution)
    floor = inflation_m + 0.5 * grid.resolution
    for _ in range(config.iterations):
        inner = band[1:-1]
        distance = _sample(sdf, grid, inner)
        gradient = np.column_stack(
            [_sample(grad_cols, grid, inner), _sample(grad_rows, grid, inner)]
        )
        # Not normalised: the gradient fades across a passage's medial axis (where the pushes
        # from both walls meet), so points settle there instead of jittering across it.
        norm = np.linalg.norm(gradient, axis=1, keepdims=True)
        direction = gradient / np.maximum(norm, 1.0)
        lack = np.clip(config.push * (config.clearance_m - distance), 0.0, config.max_step_m)
        midpoint = 0.5 * (band[:-2] + band[2:])
        moved = inner + lack[:, None] * direction + config.smoothing * (midpoint - inner)
        ok = _sample(sdf, grid, moved) >= np.minimum(floor, distance)
        band[1:-1] = np.where(ok[:, None], moved, inner)
    band = resample(band, config.spacing_m)
    if not _free(inflate(grid, inflation_m), grid, band):
        return resample(path, config.spacing_m)
    return band


def shift_sideways(path: np.ndarray, left_m: float, taper_m: float = 1.0) -> np.ndarray:
    """The path `(M, 2)` metres moved `left_m` to the left of its direction of travel; `(M, 2)`.

    The shift fades to zero over `taper_m` at both ends, so start and goal stay put. A robot
    whose footprint reaches further to one side than to the other (the arm held out sideways)
    follows the shifted path with its footprint centred where the band was.
    """
    path = np.asarray(path, dtype=float)
    if len(path) < 3 or left_m == 0:
        return path.copy()
    tangent = np.gradient(path, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-12)
    left = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
    fade = np.clip(np.minimum(arc, arc[-1] - arc) / max(taper_m, 1e-9), 0.0, 1.0)
    return path + (left_m * fade)[:, None] * left
