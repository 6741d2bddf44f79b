"""Batch queries: the clearance of many whole-body poses (base pose + arm configuration)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from npfield_wb.csv_files import read_numeric_csv
from npfield_wb.errors import InputError
from npfield_wb.footprint.configurations import group_by_configuration
from npfield_wb.footprint.images import FootprintImages
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.grid_distance import GridDistance
from npfield_wb.potential.whole_body_distance import WholeBodyDistance

POSE_COLUMNS = ("x", "y", "theta", "q1", "q2", "q3", "q4", "q5", "q6")
"""Header of a pose table: world metres and radians, one arm configuration per row."""

METHODS = ("exact", "grid")


def read_pose_table(path: str | Path) -> np.ndarray:
    """Read a CSV pose table with the header `x,y,theta,q1,...,q6`.

    Returns:
        `(N, 9) float64`.

    Raises:
        InputError: see `read_numeric_csv` (a message names the row, 1 being the first row
            under the header).
    """
    return read_numeric_csv(path, "pose file", columns=POSE_COLUMNS)[1]


def check_arm_configurations(robot: WholeBodyRobot, table: np.ndarray, source: str = "poses"):
    """Validate every row's arm configuration, naming the row of the first bad one."""
    for number, q in enumerate(table[:, 3:], start=1):
        try:
            robot.validate_q(q)
        except InputError as exc:
            raise InputError(f"{source}: row {number}: {exc}") from None


def query_poses(
    grid: OccupancyGrid,
    table: np.ndarray,
    method: str = "exact",
    config: PotentialConfig | None = None,
    robot: WholeBodyRobot | None = None,
) -> dict:
    """Clearance of whole-body poses on a map.

    Args:
        grid: the map.
        table: `(N, 9)` rows `x, y, theta, q1..q6`.
        method: `exact` (Coal whole-body signed distance) or `grid` (footprint-max SDF).
        config: potential settings (default: paper values with `s` = the map's resolution).
        robot: the whole-body model (default: the shipped Husky+UR5).

    Returns:
        `{"config", "distance_m", "potential"}` (lists in row order); `exact` adds
        `gradient`, per row `[dJ/dx, dJ/dy, dJ/dtheta]` in the world frame.
    """
    if method not in METHODS:
        raise InputError(f"unknown potential '{method}' (known: {', '.join(METHODS)})")
    robot = robot or WholeBodyRobot()
    config = config or PotentialConfig(resolution=grid.resolution)
    check_arm_configurations(robot, table)
    distance = np.empty(len(table))
    if method == "exact":
        result = WholeBodyDistance(robot, grid).along(table[:, :3], table[:, 3:])
        distance, gradient = result.distance, result.gradient
        potential = config.potential(distance)
        # dJ/dd * dd/dpose; J_o' = -w1 w2 / s / (1 + (w2 - w2 d / s)^2).
        u = config.w2 - config.w2 * distance / config.scale
        slope = -config.w1 * config.w2 / config.scale / (1.0 + u**2)
        gradient = np.where(np.isfinite(distance)[:, None], slope[:, None] * gradient, 0.0)
        return {
            "config": config.to_dict(),
            "distance_m": distance.tolist(),
            "potential": potential.tolist(),
            "gradient": gradient.tolist(),
        }
    grid_distance = GridDistance(grid, config)
    potential = np.empty(len(table))
    for q, rows in group_by_configuration(table[:, 3:]):
        distance[rows], potential[rows] = grid_distance.label(robot.footprint(q), table[rows, :3])
    return {
        "config": config.to_dict(),
        "distance_m": distance.tolist(),
        "potential": potential.tolist(),
    }


def write_query_csv(path: str | Path, table: np.ndarray, result: dict) -> Path:
    """Write the input columns plus `distance_m` and `potential` (and the gradient if any)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    extra = ["potential"]
    columns = [np.asarray(result["potential"])[:, None]]
    if "distance_m" in result:
        extra.insert(0, "distance_m")
        columns.insert(0, np.asarray(result["distance_m"])[:, None])
    if "gradient" in result:
        extra += ["dJ_dx", "dJ_dy", "dJ_dtheta"]
        columns.append(np.asarray(result["gradient"]))
    data = np.hstack([table, *columns])
    with path.open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow([*POSE_COLUMNS, *extra])
        writer.writerows([[repr(float(v)) for v in row] for row in data])
    return path


def query_model(grid: OccupancyGrid, table: np.ndarray, model=None, robot=None) -> dict:
    """Potential and world-frame gradient of whole-body poses from an NPField model.

    Each pose gets its own window, placed as in one control step.

    Args:
        grid: the map.
        table: `(N, 9)` rows `x, y, theta, q1..q6`.
        model: checkpoint path (default: the shipped model) or an `NPField`.
        robot: the whole-body model (default: the shipped Husky+UR5).

    Returns:
        `{"config", "potential", "gradient"}`; gradient rows are `[dJ/dx, dJ/dy, dJ/dtheta]`.
    """
    from npfield_wb.potential.npfield import NPField

    npfield = model if isinstance(model, NPField) else NPField(model)
    robot = robot or WholeBodyRobot()
    check_arm_configurations(robot, table)
    images = FootprintImages(
        robot, npfield.resolution, npfield.image_size, npfield.footprint_raster
    )
    potential, gradient = npfield.query(grid, table[:, :3], images.of(table[:, 3:]))
    return {
        "config": npfield.potential_config.to_dict(),
        "model": str(npfield.path),
        "potential": potential.tolist(),
        "gradient": gradient.tolist(),
    }
