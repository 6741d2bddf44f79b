"""Conservative collision checks of base poses for one arm configuration, for the SE(2) search.

The pose table (`potential.pose_table`) holds, for every cell centre and every one of `A`
headings, `d_T`: the minimum SDF over the footprint's sample points. For a pose between cells
and headings, the exact whole-body distance `d` (Coal; obstacles are tall boxes, so `d` is the
planar distance between the footprint and the blocked squares) satisfies

    d_T - lower <= d <= d_T + upper

with `d_T` looked up at the nearest cell centre and heading, where (r the cell size, R the
footprint's largest radius, dtheta = pi / A half a heading bin):

- snapping to the nearest cell centre moves every footprint point by at most `r / sqrt(2)`
  (distance is 1-Lipschitz in position), and to the nearest heading by at most `R dtheta`
  (R-Lipschitz in heading): `snap = r / sqrt(2) + R dtheta`, on both sides;
- a sample point lies on the footprint, and the SDF of its cell is at least the distance of the
  cell's centre to a blocked square (`sdf = |centre - blocked centre| - r / 2` and a square
  reaches `r / sqrt(2)` from its centre), and a point of the cell is within `r / sqrt(2)` of
  the centre: `upper = snap + r / sqrt(2)`;
- the footprint's closest point to an obstacle lies on its outline, which is sampled every
  half cell (within `r / 4` of a sample); a sample lies within `r / sqrt(2)` of its cell's
  centre; that centre's distance to a blocked square is at least `sdf - (1 / sqrt(2) - 1 / 2) r`:
  `lower = snap + (1 / sqrt(2) - 1 / 2) r + r / sqrt(2) + r / 4`. An obstacle square wholly
  inside the outline has image samples in it or in a neighbouring cell, whose SDF is then at
  most `(sqrt(2) - 1 / 2) r < lower`, so such a pose is never accepted by the table either.

A second table (`potential.pose_table.obstacle_inside`) refuses poses the first cannot: in a
wall one or two cells thick no cell's SDF is below `-r / 2`, so `d_T + upper` stays above the
margin for a footprint that such a wall crosses, and the relaxed problem of the search
(`planning.heuristic`) would pass through thin walls. It marks the cell centres and headings
with a blocked cell's centre more than `snap - r / 2` inside the footprint. A pose within
`snap` of such a cell centre and heading has that obstacle centre less than `r / 2` from its
footprint or inside it, so the obstacle's square (which holds the disc of radius `r / 2`
round its centre) overlaps the footprint: the robot penetrates the tall box, and `d < 0`.

A pose is accepted when `d_T - lower >= margin`, refused when `d_T + upper < margin` or the
second table marks it, and otherwise decided by Coal's exact distance. Each exact distance `d`
measured at a pose `P` is kept as a certificate: the distance is 1-Lipschitz in position and
R-Lipschitz in heading, so every pose within `e = |position - P| + R |heading - P's|` of `P` has
a distance in `[d - e, d + e]`, which decides it when `d - e >= margin` or `d + e < margin`
without calling Coal again. An accepted pose is therefore never closer than `margin` by the
exact distance. A motion is checked at poses at most `step_m` / `step_rad` apart, with the
margin raised by half a step's worth of motion (`step_m / 2 + R step_rad / 2`), so every pose
between two checked ones is clear too. A motion that the table already refuses at one pose costs
no exact call. A motion from a pose closer than that raised margin (a robot that stopped beside
a wall) is sampled again as finely as the pose's own distance needs (`confirm_departure`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.footprint.footprint import swept_footprint
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.planning.certificates import Certificates, decide
from npfield_wb.planning.compiled_callbacks import Callbacks, using
from npfield_wb.potential.pose_table import PoseTable, obstacle_inside, pose_table
from npfield_wb.potential.whole_body_distance import ObstacleBoxes, WholeBodyDistance
from npfield_wb.se2 import poses_between, wrap_angle

_BUCKET_CELLS = 3  # certificates are looked up in the 3 x 3 buckets around a pose
# Heading sectors of the certificate buckets. A certificate a sector or more away in heading is
# off by at least `radius * 2 pi / sectors` (about 0.25 m for the folded arm), which decides
# only poses far from the margin, and those the table already settles.
_BUCKET_SECTORS = 16


@dataclass(frozen=True)
class CollisionCheckConfig:
    """Settings of the conservative pose check.

    Attributes:
        margin_m: an accepted pose is at least this far from every obstacle (exact distance).
        headings: headings of the pose table over the full turn.
        step_m: checked poses along a motion are at most this far apart (metres).
        step_rad: and at most this far apart in heading (radians).
        refine: the pose table is built on the map's cells split this many times per side
            (the same obstacles on smaller cells): a tighter bound, so fewer Coal calls, for
            a table `refine^2` times larger.
    """

    margin_m: float = 0.05
    headings: int = 72
    step_m: float = 0.02
    step_rad: float = 0.02
    refine: int = 1

    def __post_init__(self):
        require_positive(self, ("step_m", "step_rad"), "collision check")
        require_non_negative(self, ("margin_m",), "collision check")
        if not (isinstance(self.refine, int) and self.refine >= 1):
            raise InputError("collision check setting refine must be a positive integer")
        if self.headings < 8:
            raise InputError("collision check setting headings must be at least 8")


class FootprintCollisionChecker:
    """Whether base poses of one arm configuration keep `margin_m` off the map's obstacles.

    Args:
        robot: the robot.
        grid: the map (cells beyond its edge count as obstacles).
        q: `(6,)` radians, the arm configuration; or `(K, 6)`, configurations the arm may
            have at any pose (a swept footprint: the table is that of their union, the exact
            distance the least over them, `WholeBodyDistance.swept`).
        config: check settings.
        boxes: prebuilt obstacle boxes of `grid`, to share between checkers.
    """

    def __init__(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid,
        q,
        config: CollisionCheckConfig | None = None,
        boxes: ObstacleBoxes | None = None,
    ):
        self.config = config or CollisionCheckConfig()
        self.grid = grid
        qs = np.atleast_2d(np.asarray(q, dtype=float))
        self.swept = len(qs) > 1
        if self.swept:
            self.q = np.stack([robot.validate_q(row) for row in qs])
            self.footprint = swept_footprint([robot.footprint(row) for row in self.q])
        else:
            self.q = robot.validate_q(qs[0])
            self.footprint = robot.footprint(self.q)
        fine = grid.refined(self.config.refine) if self.config.refine > 1 else grid
        self.table: PoseTable = pose_table(
            fine, self.footprint, self.config.headings, with_potential=False
        )
        self.radius_m = float(self.footprint.radius_m)
        r = fine.resolution
        snap = r / math.sqrt(2.0) + self.radius_m * math.pi / self.config.headings
        self.inside: np.ndarray = obstacle_inside(
            fine, self.footprint, self.config.headings, max(0.0, snap - r / 2.0)
        )
        """`(A, H, W) bool`: an obstacle lies inside the footprint of every pose near the
        cell centre and heading (see the module's docstring)."""
        self.upper_m = snap + r / math.sqrt(2.0)
        self.lower_m = snap + (1 / math.sqrt(2.0) - 0.5) * r + r / math.sqrt(2.0) + r / 4.0
        c = self.config
        self.motion_slack_m = c.step_m / 2.0 + self.radius_m * c.step_rad / 2.0
        self._exact = WholeBodyDistance(robot, boxes or ObstacleBoxes(grid))
        self.measure = self._exact.measure(self.q, self.swept)
        """The exact distance (metres) at one pose `(x, y, theta)`, Coal's."""
        self.certificates = Certificates(
            self.table, grid.resolution * _BUCKET_CELLS, _BUCKET_SECTORS
        )
        self.exact_calls = 0

    def table_distance(self, poses: np.ndarray) -> np.ndarray:
        """`(N,)` metres: `d_T` at the nearest cell centre and heading of each `(N, 3)` pose;
        `-inf` for poses off the map."""
        return self._looked_up(poses)[0]

    def _looked_up(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`(d_T (N,), refused (N,) bool)` of `(N, 3)` poses at their nearest cell centre and
        heading: `-inf` and refused off the map; refused where `inside` marks the bin."""
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        t = self.table
        a, h, w = t.distance.shape
        col = np.rint((poses[:, 0] - t.x0) / t.resolution).astype(np.int64)
        row = np.rint((poses[:, 1] - t.y0) / t.resolution).astype(np.int64)
        k = np.rint((wrap_angle(poses[:, 2]) + np.pi) / (2 * np.pi / a)).astype(np.int64) % a
        on_map = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        at = (k * h + row) * w + col
        if on_map.all():
            # The search's motions lie on the map: one flat lookup each, no masking.
            return t.distance.ravel().take(at), self.inside.ravel().take(at)
        distance = np.full(len(poses), -np.inf)
        refused = np.ones(len(poses), dtype=bool)
        distance[on_map] = t.distance.ravel().take(at[on_map])
        refused[on_map] = self.inside.ravel().take(at[on_map])
        return distance, refused

    def valid(self, poses: np.ndarray, motion: bool = False) -> np.ndarray:
        """`(N,) bool`: poses at least `margin_m` off obstacles by the exact distance.

        `motion`: the poses sample a motion at most `step_m` / `step_rad` apart; the margin
        then also covers the poses between them.
        """
        poses = np.atleast_2d(np.asarray(poses, dtype=float))
        refused, ok, _ = self.screen(poses, np.arange(len(poses)), motion)
        unsure = np.flatnonzero(~refused & ~ok)
        if len(unsure):
            margin = self._margin(motion)
            ok[unsure] = self._decide_at(poses[unsure], margin, stop_early=False)
        return ok

    def valid_motions(
        self, poses: np.ndarray, motions: np.ndarray | None, motion: bool = True
    ) -> np.ndarray:
        """Whether each motion is clear at all of its poses.

        Args:
            poses: `(N, 3)` the poses of all motions.
            motions: `(N,) int` the motion each pose belongs to (`0 .. M - 1`); None: every
                pose is a motion of its own.
            motion: as in `valid`.

        Returns:
            `(M,) bool`. A motion the table already refuses at one pose costs no exact call.
        """
        poses = np.asarray(poses, dtype=float)
        if motions is None:
            motions = np.arange(len(poses))
        refused, settled, _ = self.screen(poses, motions, motion)
        clear = ~refused
        for m in np.flatnonzero(clear):
            rows = np.flatnonzero((motions == m) & ~settled)
            if len(rows):
                clear[m] = self.confirm(poses[rows], motion)
        return clear

    def screen(
        self, poses: np.ndarray, motions: np.ndarray, motion: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The table's verdict, without Coal: `(refused (M,) bool, settled (N,) bool, d_T (N,))`.

        A refused motion has a pose the table refuses; a settled pose is one the table accepts.
        The other poses of a motion that is not refused still need `confirm`.
        """
        margin = self._margin(motion)
        d, inside = self._looked_up(poses)
        bad = inside | (d + self.upper_m < margin)
        refused = np.bincount(motions, weights=bad, minlength=int(motions.max()) + 1) > 0
        return refused, d - self.lower_m >= margin, d

    def confirm(self, poses: np.ndarray, motion: bool = True) -> bool:
        """Whether all `poses (K, 3)` are clear, deciding what the table cannot from the exact
        distances measured so far (certificates), or else with Coal."""
        margin = self._margin(motion)
        return self._all_clear(np.asarray(poses, dtype=float), margin)

    def confirm_departure(self, start: np.ndarray, poses: np.ndarray) -> bool:
        """Whether the motion from `start (3,)` through `poses (K, 3)` (samples of a motion,
        as `confirm` takes them) keeps `margin_m` all along, where `start` is clear but
        closer than a motion's margin (`margin_m` plus half a step's worth of motion), so
        that `confirm` refuses every motion from it, even one straight away from the
        obstacle. The motion is sampled again as finely as the start's exact distance needs
        (half of what it has beyond `margin_m` covers the motion between two samples, at
        most a millimetre apart), and each sample is decided as `confirm` decides them."""
        start = np.asarray(start, dtype=float)
        d0 = float(self.clearance(start[None])[0])
        c = self.config
        if d0 < c.margin_m:
            return False
        step = float(np.clip((d0 - c.margin_m) / (1.0 + self.radius_m), 1e-3, c.step_m))
        chain = np.vstack([start[None], np.asarray(poses, dtype=float)])
        dense = np.vstack([start[None], poses_between(chain, step, step)[0]])
        margin = c.margin_m + step / 2.0 + self.radius_m * step / 2.0
        settled = self.table_distance(dense) - self.lower_m >= margin
        return self._all_clear(dense[~settled], margin)

    def _margin(self, motion: bool) -> float:
        """The distance a pose must keep: `margin_m`, plus a motion's slack for the poses
        between its samples."""
        return self.config.margin_m + (self.motion_slack_m if motion else 0.0)

    def _all_clear(self, poses: np.ndarray, margin: float) -> bool:
        """Whether all `poses (K, 3)` keep `margin`, closest by the table first: where one is
        not clear it is most often that one, and the rest then need no exact distance."""
        if len(poses) > 1:
            poses = poses[np.argsort(self.table_distance(poses), kind="stable")]
        return bool(self._decide_at(poses, margin, stop_early=True).all())

    def _decide_at(self, poses: np.ndarray, margin: float, stop_early: bool) -> np.ndarray:
        """`(N,) bool`: whether each pose keeps `margin` by the exact distance, from the kept
        distances where they decide, else from Coal (the compiled search's own `decide`)."""
        poses = np.ascontiguousarray(poses, dtype=float)
        ok = np.zeros(len(poses), dtype=bool)
        store = self.certificates
        store.reserve(len(poses))
        with using(_OwnExact(self)):
            decide(
                poses,
                len(poses),
                0,
                margin,
                stop_early,
                self.radius_m,
                Certificates.as_members([store])[0],
                store.par,
                store.ipar,
                ok,
            )
        return ok

    def exact(self, x: float, y: float, theta: float) -> float:
        """Coal's exact distance (metres) at one pose, counted in `exact_calls`: what the
        checks ask for where the tables and the kept distances do not decide."""
        self.exact_calls += 1
        return float(self.measure(x, y, theta))

    def clearance(self, poses: np.ndarray) -> np.ndarray:
        """`(N,)` metres: the exact whole-body distance of the poses (Coal)."""
        if self.swept:
            return self._exact.swept(np.atleast_2d(poses), self.q)
        return self._exact.distances(np.atleast_2d(poses), self.q)

    def table_distances(self) -> np.ndarray:
        """`(A, H, W)` metres: the whole table of `d_T`."""
        return self.table.distance

    def pose_masks(self) -> tuple[np.ndarray, np.ndarray]:
        """`(possible, likely)`, each `(A, H, W) bool` over the table's headings and cells, at
        the margin of a motion: `possible` where the tables do not refuse the pose at the
        cell centre and heading (so a clear pose nearby has its bin `possible`), `likely`
        where its nominal distance `d_T` already clears the margin."""
        margin = self._margin(True)
        d = self.table.distance
        return (d + self.upper_m >= margin) & ~self.inside, d >= margin


class _OwnExact(Callbacks):
    """Coal's exact distance of one checker, for its own checks."""

    def __init__(self, checker: FootprintCollisionChecker):
        self.checker = checker

    def exact(self, member, x, y, theta):
        return self.checker.exact(x, y, theta)


class AllOfCheckers:
    """The check for a robot whose arm may take any of several configurations on the way: a
    pose is clear when it is clear for every one. Same interface as
    `FootprintCollisionChecker` (the tables share the map's cells and headings)."""

    def __init__(self, checkers: list[FootprintCollisionChecker]):
        if not checkers:
            raise InputError("no arm configuration to check")
        self.checkers = checkers
        self.table = checkers[0].table
        self.config = checkers[0].config
        self.radius_m = max(c.radius_m for c in checkers)

    @property
    def exact_calls(self) -> int:
        return sum(c.exact_calls for c in self.checkers)

    def table_distance(self, poses: np.ndarray) -> np.ndarray:
        return np.min([c.table_distance(poses) for c in self.checkers], axis=0)

    def table_distances(self) -> np.ndarray:
        return np.min([c.table_distances() for c in self.checkers], axis=0)

    def pose_masks(self) -> tuple[np.ndarray, np.ndarray]:
        masks = [c.pose_masks() for c in self.checkers]
        return (
            np.logical_and.reduce([p for p, _ in masks]),
            np.logical_and.reduce([k for _, k in masks]),
        )

    def screen(self, poses, motions, motion: bool = True):
        parts = [c.screen(poses, motions, motion) for c in self.checkers]
        refused = np.logical_or.reduce([r for r, _, _ in parts])
        settled = np.logical_and.reduce([s for _, s, _ in parts])
        return refused, settled, np.min([d for _, _, d in parts], axis=0)

    def confirm(self, poses: np.ndarray, motion: bool = True) -> bool:
        return all(c.confirm(poses, motion) for c in self.checkers)

    def confirm_departure(self, start: np.ndarray, poses: np.ndarray) -> bool:
        return all(c.confirm_departure(start, poses) for c in self.checkers)

    def valid_motions(self, poses, motions, motion: bool = True) -> np.ndarray:
        return np.logical_and.reduce(
            [c.valid_motions(poses, motions, motion) for c in self.checkers]
        )

    def valid(self, poses: np.ndarray, motion: bool = False) -> np.ndarray:
        return np.logical_and.reduce([c.valid(poses, motion) for c in self.checkers])

    def clearance(self, poses: np.ndarray) -> np.ndarray:
        return np.min([c.clearance(poses) for c in self.checkers], axis=0)
