"""The exact grid potential as an MPC provider: a pose table per arm pose, smoothed by B-splines.

The non-neural baseline: the footprint-max grid potential (the paper's labels) is tabulated over
(x, y, theta) for each arm configuration the run will use, once, and the solver evaluates a cubic
tensor-product B-spline whose control points are the table's values. The spline is a convex
combination of nearby control points, so it never overshoots them (no wells or bumps); it
smooths the field over about a cell and a heading step. (Raising each control point to the
largest of its neighbours would keep thin peaks whole, but inflated the field so much that twice
as many generated scenarios stalled, for the same collisions.) Its gradient is the derivative
spline, built from differences of the control points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.providers import PotentialProvider, StepParameters
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.pose_table import (
    PoseTable,
    check_table_size,
    pose_table,
    refreshed_pose_table,
)

TABLE_PAD = 3  # cells beyond the map's edge, so the spline is valid up to it
KEPT_TABLE_VALUES = 10_000_000  # tables up to this size are kept for partial map updates


@dataclass(frozen=True)
class GridProviderConfig:
    """Settings of the grid provider.

    Attributes:
        headings: table headings over the full turn (48: 7.5 degrees, which moves an
            outstretched arm's tip by about 0.16 m).
        potential: potential settings (None: the paper's, `s` = the map's resolution).
        resolution: metres per table cell (None: the map's). A finer one must divide the
            map's cells evenly (0.02 on a 0.10 m map); the map is refined to it (the same
            obstacles on smaller cells) and the signed distance and footprint are sampled on
            it, while `s` stays the map's resolution unless `potential.s` sets it: the
            potential is the same function of distance, only tabulated finer. A 2 cm table of
            a 14 m map holds 25 times the values of a 10 cm one (`npfield-wb bench tables`).
    """

    headings: int = 48
    potential: PotentialConfig | None = None
    resolution: float | None = None

    def __post_init__(self):
        if self.headings < 4:
            raise InputError(f"the grid provider needs at least 4 headings, got {self.headings}")
        if self.resolution is not None and not (
            np.isfinite(self.resolution) and self.resolution > 0
        ):
            raise InputError(f"table resolution must be positive, got {self.resolution}")

    def table_grid(self, grid: OccupancyGrid) -> OccupancyGrid:
        """The grid the tables are built on: `grid`, refined to `resolution`."""
        if self.resolution is None:
            return grid
        factor = grid.resolution / self.resolution
        whole = round(factor)
        if whole < 1 or abs(factor - whole) > 1e-6:
            raise InputError(
                f"table resolution {self.resolution} m must be no coarser than the map's "
                f"{grid.resolution} m cells and divide them evenly"
            )
        # Refining a large map far enough would exhaust memory before the table is refused.
        fine_shape = (grid.height * whole, grid.width * whole)
        check_table_size(fine_shape, self.resolution, self.headings, TABLE_PAD)
        return grid.refined(whole)

    def potential_on(self, grid: OccupancyGrid) -> PotentialConfig:
        """The potential settings, `s` the map's resolution unless `potential` sets it."""
        if self.potential is None:
            return PotentialConfig(s=grid.resolution)
        if self.potential.s is None:
            return replace(self.potential, s=grid.resolution)
        return self.potential

    def table(self, grid: OccupancyGrid, footprint: Footprint) -> PoseTable:
        """The pose table of a footprint on `grid`, at this resolution, padded for the spline."""
        return pose_table(
            self.table_grid(grid), footprint, self.headings, self.potential_on(grid), TABLE_PAD
        )

    def refreshed(
        self, table: PoseTable, before: OccupancyGrid, after: OccupancyGrid, footprint: Footprint
    ) -> PoseTable:
        """`table(after, footprint)` from the table on `before`, rebuilt only where the
        change can reach (`potential.pose_table.refreshed_pose_table`)."""
        return refreshed_pose_table(
            table,
            self.table_grid(before),
            self.table_grid(after),
            footprint,
            self.potential_on(after),
            TABLE_PAD,
        )


def _uniform_knots(first: float, step: float, count: int) -> list[float]:
    # Cubic basis function i is centred on node i: knots run from two steps before the first.
    return list(first + step * (np.arange(count + 4) - 2.0))


def table_spline(table: PoseTable) -> ca.Function:
    """`(J, dJ) = f(pose (3,))`: the cubic B-spline of a pose table and its gradient.

    Headings wrap: the table is extended periodically by three headings on each side.
    """
    res, step = table.resolution, 2 * np.pi / len(table.headings)
    coeffs = np.concatenate([table.potential[-3:], table.potential, table.potential[:3]])
    a, h, w = coeffs.shape
    kx = _uniform_knots(table.x0, res, w)
    ky = _uniform_knots(table.y0, res, h)
    kt = _uniform_knots(table.headings[0] - 3 * step, step, a)
    pose = ca.MX.sym("pose", 3)
    point = ca.vertcat(pose[0], pose[1], ca.atan2(ca.sin(pose[2]), ca.cos(pose[2])))

    def spline(name, c, knots, degree):
        # Coefficients run x fastest, then y, then heading (column-major over (x, y, theta)).
        # Function.bspline takes them as a plain vector: half the time and memory of a DM.
        coefficients = np.ascontiguousarray(c).ravel()
        return ca.Function.bspline(name, knots, coefficients, degree, 1, {})(point)

    value = spline("J", coeffs, [kx, ky, kt], [3, 3, 3])
    # The derivative of a uniform cubic spline: differences over the step, degree 2, inner knots.
    grad = ca.vertcat(
        spline("dJ_dx", np.diff(coeffs, axis=2) / res, [kx[1:-1], ky, kt], [2, 3, 3]),
        spline("dJ_dy", np.diff(coeffs, axis=1) / res, [kx, ky[1:-1], kt], [3, 2, 3]),
        spline("dJ_dtheta", np.diff(coeffs, axis=0) / step, [kx, ky, kt[1:-1]], [3, 3, 2]),
    )
    return ca.Function("pose_table_spline", [pose], [value, grad], ["pose"], ["J", "dJ"])


class GridPotentialProvider(PotentialProvider):
    """Exact grid potential for a known set of arm configurations on one map.

    The tables are built at construction (about 0.3 s per configuration on a 14 m map at
    0.1 m, 13 s at 2 cm); the per-stage parameter is a one-hot choice of configuration, so an
    arm schedule known ahead is previewed over the horizon as with NPField. A map that
    changes (`update_map`) has its tables rebuilt where the change reaches.

    Args:
        robot: the robot.
        grid: the map.
        configurations: `(K, 6)` arm configurations the run may use.
        config: provider settings.
    """

    name = "grid"
    # The coefficients (millions, new for every map and arm) would become C constants: compiling
    # would take longer than the run, while the VM evaluates a spline natively in microseconds.
    compilable = False

    def __init__(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid,
        configurations: np.ndarray,
        config: GridProviderConfig | None = None,
    ):
        self.config = config or GridProviderConfig()
        start = time.perf_counter()
        qs = np.unique(np.atleast_2d(np.asarray(configurations, dtype=float)), axis=0)
        self.grid = grid
        self.configurations = qs
        self._footprints = [robot.footprint(q) for q in qs]
        # One table at a time: at 2 cm each holds tens of millions of values. Small ones are
        # kept, so a map update rebuilds only where it reaches.
        splines, self._tables = [], []
        for footprint in self._footprints:
            table = self.config.table(grid, footprint)
            splines.append(table_spline(table))
            self._tables.append(table if table.distance.size <= KEPT_TABLE_VALUES else None)
        self._function = self._combined(splines)
        self.build_s = time.perf_counter() - start
        self.update_s = 0.0

    def _combined(self, splines: list[ca.Function]) -> ca.Function:
        pose = ca.MX.sym("pose", 3)
        choice = ca.MX.sym("choice", len(splines))
        value, grad = 0, 0
        for k, spline in enumerate(splines):
            v, g = spline(pose)
            value, grad = value + choice[k] * v, grad + choice[k] * g
        return ca.Function("grid_potential", [pose, choice], [value, grad])

    def update_map(self, grid: OccupancyGrid) -> bool:
        """Take a changed map (same shape, resolution and origin): each table is rebuilt where
        the change reaches, and `function()` is a new function (an MPC built on the old one
        must be rebuilt). Returns True; `update_s` holds the seconds it took."""
        if grid.shape != self.grid.shape or grid.resolution != self.grid.resolution:
            raise InputError("a map update must keep the map's shape and resolution")
        start = time.perf_counter()
        splines = []
        for k, footprint in enumerate(self._footprints):
            kept = self._tables[k]
            if kept is None:
                table = self.config.table(grid, footprint)
            else:
                table = self._tables[k] = self.config.refreshed(kept, self.grid, grid, footprint)
            splines.append(table_spline(table))
        self.grid = grid
        self._function = self._combined(splines)
        self.update_s = time.perf_counter() - start
        return True

    @property
    def size(self) -> int:
        return len(self.configurations)

    def function(self) -> ca.Function:
        return self._function

    def step_parameters(self, grid, pose, arm) -> StepParameters:
        if grid is not self.grid:
            raise InputError("the grid provider was built for another map")
        arm = np.atleast_2d(np.asarray(arm, dtype=float))
        # Configurations that differ by whole turns of a joint are the same arm pose.
        turns = arm[:, None, :] - self.configurations[None]
        match = np.all(np.abs((turns + np.pi) % (2 * np.pi) - np.pi) <= 1e-9, axis=2)
        missing = ~match.any(axis=1)
        if missing.any():
            raise InputError(
                f"arm configuration {arm[np.argmax(missing)].tolist()} is not among the "
                f"{self.size} the grid provider was built for"
            )
        return StepParameters(match.astype(float))
