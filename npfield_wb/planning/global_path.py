"""The global path the MPC tracks: Theta* sized by the footprint, then centred in its passages."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.path_centring import PathCentringConfig, centre_path, shift_sideways
from npfield_wb.planning.theta_star import theta_star


@dataclass(frozen=True)
class GlobalPathConfig:
    """How the global path is made.

    Attributes:
        inflation_m: Theta* plans on the map inflated by this radius. None: half the lateral
            span of the footprints the robot will have (across the direction of travel; for
            the folded or outstretched arm the base's half width, the inscribed circle,
            for the arm held sideways more), so a passage the footprint can not
            pass straight through is not planned through.
        margin_m: Theta* first tries the map inflated by this much more, so the path keeps
            off corners that the footprint sweeps while turning; where that closes every
            path, it plans with the bare inflation.
        centring: move the path away from walls (`planning.path_centring`); None keeps the
            shortest path as Theta* gives it.
    """

    inflation_m: float | None = None
    margin_m: float = 0.15
    centring: PathCentringConfig | None = field(default_factory=PathCentringConfig)


@dataclass(frozen=True)
class GlobalPath:
    """A planned global path.

    Attributes:
        points: `(K, 2)` metres, start to goal, for the base centre.
        inflation_m: the inflation Theta* planned with.
        lateral_offset_m: how far left of the base the footprint's lateral span is centred:
            the centred path is shifted right by it, away from the ends (0 when the path is
            not centred or `inflation_m` is given).
    """

    points: np.ndarray
    inflation_m: float
    lateral_offset_m: float


def lateral_span(robot: WholeBodyRobot, configurations: np.ndarray) -> tuple[float, float]:
    """`(right, left)` metres: the lowest and highest base-frame y of the footprints of
    `configurations (K, 6)` (right is negative)."""
    boxes = np.array([robot.footprint(q).bbox for q in np.atleast_2d(configurations)])
    return float(boxes[:, 1].min()), float(boxes[:, 3].max())


def plan_global_path(
    grid: OccupancyGrid,
    robot: WholeBodyRobot,
    start_xy,
    goal_xy,
    configurations: np.ndarray,
    config: GlobalPathConfig | None = None,
) -> GlobalPath:
    """Theta* from `start_xy (2,)` to `goal_xy (2,)` for a robot whose arm takes
    `configurations (K, 6)` on the way.

    Raises:
        InputError: no path on the map inflated by `inflation_m` (the message gives it: a
            footprint too wide for every passage is told so, not driven into one).
    """
    config = config or GlobalPathConfig()
    right, left = lateral_span(robot, configurations)
    inflation = config.inflation_m if config.inflation_m is not None else (left - right) / 2
    # Only a sized and centred path is moved to centre the span.
    offset = (left + right) / 2 if config.inflation_m is None and config.centring else 0.0
    path = None
    if config.margin_m > 0:
        path = theta_star(grid, start_xy, goal_xy, inflation + config.margin_m)
    if path is None:
        path = theta_star(grid, start_xy, goal_xy, inflation)
    if path is None:
        raise InputError(
            f"no global path between start and goal for this footprint (the map inflated by "
            f"{inflation:.2f} m, half its lateral span, closes every passage)"
        )
    if config.centring is not None:
        path = centre_path(grid, path, inflation, config.centring)
        path = shift_sideways(path, -offset)
    return GlobalPath(np.asarray(path, dtype=float), float(inflation), float(offset))
