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
import shapely

from npfield_wb.errors import InputError
from npfield_wb.footprint.configurations import configuration_key, group_by_configuration
from npfield_wb.footprint.footprint import Footprint
from npfield_wb.footprint.joint_reach import joint_reaches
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
from npfield_wb.se2 import wrap_angle

TABLE_PAD = 3  # cells beyond the map's edge, so the spline is valid up to it
KEPT_TABLE_VALUES = 10_000_000  # tables up to this size are kept for partial map updates
KEPT_KEY_TABLES = 16  # a moving arm's key tables kept; the least recently used go first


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
        key_spacing_m: with a moving arm (`GridPotentialProvider.prepare`), a new key
            configuration is taken along the trajectory where the arm's points may have
            moved this far since the last key (`sum_j r_j |dq_j|`, `r` the joints'
            reaches).
    """

    headings: int = 48
    potential: PotentialConfig | None = None
    resolution: float | None = None
    key_spacing_m: float = 0.15

    def __post_init__(self):
        if self.headings < 4:
            raise InputError(f"the grid provider needs at least 4 headings, got {self.headings}")
        if self.resolution is not None and not (
            np.isfinite(self.resolution) and self.resolution > 0
        ):
            raise InputError(f"table resolution must be positive, got {self.resolution}")
        if not (np.isfinite(self.key_spacing_m) and self.key_spacing_m > 0):
            raise InputError(f"key spacing must be positive, got {self.key_spacing_m}")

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
        """The pose table of a footprint on `grid`, at this resolution, padded for the spline.
        Beyond the map's edge is free space, as the exact distance, the planner and the
        safety filter see it (`potential.pose_table.padded_signed_distance`)."""
        return pose_table(
            self.table_grid(grid),
            footprint,
            self.headings,
            self.potential_on(grid),
            TABLE_PAD,
            outside_is_obstacle=False,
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
            outside_is_obstacle=False,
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
    0.1 m, 13 s at 2 cm); the per-stage parameter is the number of the configuration's table,
    and only that table's spline is evaluated, so an arm schedule known ahead is previewed
    over the horizon as with NPField. A map that
    changes (`update_map`) has its tables rebuilt where the change reaches.

    A moving arm (`prepare`: the configurations of the trajectory's stages) cannot have a
    table per configuration. Key configurations are taken along it every `key_spacing_m`
    of arm motion; each stage uses the table of the smallest key whose footprint contains
    the stage's (so its potential is never below the stage's own: conservative), and where
    no key does, that of the nearest key (in arm motion), which `stats()` counts
    (`stages_nearest`).

    An arm configuration the provider was not told of (neither built for nor prepared: an
    arm the robot reports that the plan did not expect) becomes a key of its own, unless
    the footprint of a key it already has contains its footprint. Its potential is then
    exact, at the cost of one table build in the step that first meets it.

    A key's table is built the first time a stage uses it, so `function()` changes then;
    `stats()` gives the tables built and the seconds they took. At most `KEPT_KEY_TABLES`
    key tables are kept (tens of megabytes each on a 14 m map): the least recently used is
    dropped, and built again should a stage need it again.

    Args:
        robot: the robot.
        grid: the map.
        configurations: `(K, 6)` arm configurations the run may use.
        config: provider settings.
    """

    name = "grid"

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
        self._splines = splines
        self._function = self._combined(splines)
        self.build_s = time.perf_counter() - start
        self.update_s = 0.0
        self._robot = robot
        self._keys = np.empty((0, 6))  # a moving arm's key configurations
        self._key_of: dict[bytes, tuple[int, bool]] = {}  # stage arm -> (slot, contained)
        self._key_polygons: list = []
        self._prepared = False  # keys from `prepare` (else from arms met unannounced)
        self.tables_built, self.table_s = 0, 0.0
        self._used: dict[int, int] = {}  # key slot -> the step that last used it
        self._steps = 0
        self.stages_contained = self.stages_nearest = 0

    def _combined(self, splines: list[ca.Function | None]) -> ca.Function:
        """The potential of the table the stage's parameter (a slot number) chooses among
        `splines`; only that one is evaluated (a CasADi switch). None: a key not built yet,
        which no stage chooses (0, as any slot out of range)."""
        pose, slot = ca.MX.sym("pose", 3), ca.MX.sym("slot", 1)
        zero = ca.Function("no_table", [pose], [ca.MX(0.0), ca.MX.zeros(3)])
        cases = [zero if spline is None else spline for spline in splines]
        switch = ca.Function.conditional("pose_tables", cases, zero)
        value, grad = switch(slot, pose)
        return ca.Function("grid_potential", [pose, slot], [value, grad])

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
        # A moving arm's keys are built again on the new map when next used.
        self._splines = splines + [None] * len(self._keys)
        self._function = self._combined(self._splines)
        self.update_s = time.perf_counter() - start
        return True

    def prepare(self, configurations: np.ndarray) -> None:
        """Take key configurations along a moving arm's stages `(M, 6)` (in time order) and
        decide each stage's key; their tables are built when first used."""
        qs = np.atleast_2d(np.asarray(configurations, dtype=float))
        reach = joint_reaches(self._robot)[0]
        keys = [qs[0]]
        for q in qs[1:]:
            if float(np.abs(q - keys[-1]) @ reach) > self.config.key_spacing_m:
                keys.append(q)
        fixed = len(self.configurations)
        self._keys = np.array(keys)
        self._key_polygons = [self._robot.footprint(q).polygon for q in keys]
        for polygon in self._key_polygons:
            shapely.prepare(polygon)
        self._splines = self._splines[:fixed] + [None] * len(keys)
        self._function = self._combined(self._splines)
        self._key_of, self._used = {}, {}  # an earlier trajectory's slots are not these
        self._prepared = True
        for q, _ in group_by_configuration(qs):
            self._slot(q)

    def _slot(self, q: np.ndarray) -> tuple[int, bool]:
        """The table slot of a stage's arm `q (6,)` and whether its table contains it: a
        configuration built at construction, else a key (see the class docstring)."""
        key = configuration_key(q)
        found = self._key_of.get(key)
        if found is not None:
            return found
        # Configurations that differ by whole turns of a joint are the same arm pose.
        turns = q[None] - self.configurations
        same = np.all(np.abs(wrap_angle(turns)) <= 1e-9, axis=1)
        if same.any():
            found = (int(np.argmax(same)), True)
        else:
            polygon = self._robot.footprint(q).polygon
            inside = [
                k
                for k, key_polygon in enumerate(self._key_polygons)
                if key_polygon.contains(polygon)
            ]
            if inside:
                k = min(inside, key=lambda k: self._key_polygons[k].area)
            elif self._prepared:
                reach = joint_reaches(self._robot)[0]
                k = int(np.argmin(np.abs(self._keys - q) @ reach))
            else:
                k, inside = self._new_key(q, polygon), True
            found = (len(self.configurations) + k, bool(inside))
        self._key_of[key] = found
        return found

    def _new_key(self, q: np.ndarray, polygon) -> int:
        """Add `q (6,)` as a key (its table built when first used); returns its index."""
        shapely.prepare(polygon)
        self._keys = np.vstack([self._keys, q])
        self._key_polygons.append(polygon)
        self._splines.append(None)
        return len(self._keys) - 1

    def stats(self) -> dict:
        """Tables built for a moving arm's keys, the seconds they took, and how many stages
        (over all steps) used a key whose footprint contains theirs, or the nearest one."""
        return {
            "tables_built": self.tables_built,
            "table_build_s": self.table_s,
            "key_configurations": len(self._keys),
            "stages_contained": self.stages_contained,
            "stages_nearest": self.stages_nearest,
        }

    @property
    def size(self) -> int:
        return 1

    def function(self) -> ca.Function:
        return self._function

    def step_parameters(self, grid, pose, arm) -> StepParameters:
        if grid is not self.grid:
            raise InputError("the grid provider was built for another map")
        start = time.perf_counter()
        arm = np.atleast_2d(np.asarray(arm, dtype=float))
        choice = np.zeros((len(arm), 1))
        fixed = len(self.configurations)
        self._steps += 1
        missing = []
        for q, rows in group_by_configuration(arm):
            slot, contained = self._slot(q)
            choice[rows, 0] = slot
            if slot >= fixed:
                self.stages_contained += len(rows) * contained
                self.stages_nearest += len(rows) * (not contained)
                self._used[slot] = self._steps
                if self._splines[slot] is None and slot not in missing:
                    missing.append(slot)
        if missing:
            self._build_keys(missing)
        return StepParameters(choice, time.perf_counter() - start)

    def _build_keys(self, slots: list[int]) -> None:
        """Build the tables of keys the first time stages use them, dropping those of the
        keys least recently used beyond `KEPT_KEY_TABLES` (`function()` changes)."""
        began = time.perf_counter()
        fixed = len(self.configurations)
        for slot in slots:
            q = self._keys[slot - fixed]
            self._splines[slot] = table_spline(
                self.config.table(self.grid, self._robot.footprint(q))
            )
            self.tables_built += 1
        built = [k for k in range(fixed, len(self._splines)) if self._splines[k] is not None]
        for slot in sorted(built, key=lambda k: self._used.get(k, 0))[
            : max(0, len(built) - KEPT_KEY_TABLES)
        ]:
            if self._used.get(slot, 0) < self._steps:
                self._splines[slot] = None
        self._function = self._combined(self._splines)
        self.table_s += time.perf_counter() - began
