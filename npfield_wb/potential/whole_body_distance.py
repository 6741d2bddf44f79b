"""The whole-body distance: Coal's exact signed distance between the posed robot and the map.

One engine serves every exact measurement of the project: the exact labels of the datasets,
the safety filter, the clearance report of a run and the benchmarks' collision counts.

Obstacles are the blocked cells merged into rectangles and extruded into tall boxes, so a
penetration depth is that of a whole wall or block, not of one cell. The whole-body signed
distance is the minimum over the robot's convex pieces and the boxes; a branch-and-bound over
(piece, box) pairs, ordered by a lower bound from their 2D bounding boxes, keeps it exact while
calling Coal on a handful of pairs per pose.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import coal
import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.configurations import (
    PerConfiguration,
    configuration_key,
    group_by_configuration,
)
from npfield_wb.footprint.convex import convex_polygons_2d, is_axis_aligned_rectangle
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.rectangles import merge_rectangles, rectangles_to_world
from npfield_wb.potential.distance_bounds import _near_boxes, _pair_bounds, _take_least
from npfield_wb.se2 import as_poses, rotation

BOX_Z = (-10.0, 10.0)
"""Vertical extent of obstacle boxes, metres: far beyond the robot, so that no pose escapes a
box over its top and distances are those of the footprint in the plane."""

_BOUND_SLACK = 1e-3  # metres; the 2D rings of cylinders are inscribed polygons
PRUNE_FROM_POSES = 8  # a configuration measured at this many poses at once has its pieces pruned


@dataclass(frozen=True)
class WholeBodyDistanceResult:
    """Whole-body signed distances of many poses.

    Attributes:
        distance: `(N,)` metres, negative when penetrating (the deepest piece-box penetration).
        gradient: `(N, 3)`: d distance / d (x, y, theta) of the base, from Coal's normal.
        robot_point: `(N, 3)` world metres, the robot's witness point.
        obstacle_point: `(N, 3)` world metres, the obstacle's witness point.
    """

    distance: np.ndarray
    gradient: np.ndarray
    robot_point: np.ndarray
    obstacle_point: np.ndarray


class ObstacleBoxes:
    """The blocked cells of a grid as Coal boxes, with a bucket index for neighbourhood queries.

    Args:
        grid: the map.
        bucket_m: side of the index's buckets, metres.
    """

    def __init__(self, grid: OccupancyGrid, bucket_m: float = 2.0):
        self.grid = grid
        self.boxes = rectangles_to_world(
            merge_rectangles(grid.blocked), grid.resolution, grid.origin
        )
        """`(K, 4)` metres, `[xmin, ymin, xmax, ymax]`."""
        z0, z1 = BOX_Z
        self.geometries = []
        self.transforms = []
        for xmin, ymin, xmax, ymax in self.boxes:
            self.geometries.append(coal.Box(xmax - xmin, ymax - ymin, z1 - z0))
            centre = np.array([(xmin + xmax) / 2, (ymin + ymax) / 2, (z0 + z1) / 2])
            self.transforms.append(coal.Transform3s(np.eye(3), centre))
        self.bucket_m = float(bucket_m)
        # The buckets each box overlaps, as one sorted list per bucket of a dense grid.
        lo = np.floor(self.boxes[:, :2] / bucket_m).astype(np.int64)
        hi = np.floor(self.boxes[:, 2:] / bucket_m).astype(np.int64)
        self._corner = lo.min(axis=0) if len(lo) else np.zeros(2, np.int64)
        shape = (hi.max(axis=0) - self._corner + 1) if len(hi) else np.ones(2, np.int64)
        self._shape = shape.astype(np.int64)
        cells, members = [], []
        for k in range(len(self.boxes)):
            bx, by = np.meshgrid(
                np.arange(lo[k, 0], hi[k, 0] + 1), np.arange(lo[k, 1], hi[k, 1] + 1), indexing="ij"
            )
            flat = (bx.ravel() - self._corner[0]) * self._shape[1] + (by.ravel() - self._corner[1])
            cells.append(flat)
            members.append(np.full(len(flat), k))
        cells = np.concatenate(cells) if cells else np.empty(0, np.int64)
        members = np.concatenate(members) if members else np.empty(0, np.int64)
        order = np.lexsort((members, cells))
        self._items = members[order].astype(np.int64)
        self._starts = np.searchsorted(cells[order], np.arange(int(np.prod(self._shape)) + 1))
        self._occupied = len(np.unique(cells))
        self._buckets: dict[tuple[int, int], list[int]] = {}
        for k in range(len(self.boxes)):
            for bx in range(lo[k, 0], hi[k, 0] + 1):
                for by in range(lo[k, 1], hi[k, 1] + 1):
                    self._buckets.setdefault((bx, by), []).append(k)
        self._stamp = np.zeros(len(self.boxes) + 1, np.int64)  # the last: the latest tag

    def __len__(self) -> int:
        return len(self.boxes)

    def near(self, x: float, y: float, radius: float) -> np.ndarray:
        """Indices of the boxes that may lie within `radius` of the point `(x, y)`."""
        b = self.bucket_m
        if (2 * radius / b + 1) ** 2 > len(self._buckets):
            return np.arange(len(self.boxes))
        found: set[int] = set()
        for bx in range(int(np.floor((x - radius) / b)), int(np.floor((x + radius) / b)) + 1):
            for by in range(int(np.floor((y - radius) / b)), int(np.floor((y + radius) / b)) + 1):
                found.update(self._buckets.get((bx, by), ()))
        return np.fromiter(found, dtype=np.int64, count=len(found))

    def near_sorted(self, x: float, y: float, radius: float) -> np.ndarray:
        """`near`'s boxes, ascending, found in compiled code (what a distance alone needs:
        their order decides only which of equally close pairs gives the witness points)."""
        b = self.bucket_m
        if (2 * radius / b + 1) ** 2 > self._occupied:
            return np.arange(len(self.boxes))
        return _near_boxes(
            x, y, radius, b, self._corner, self._shape, self._starts, self._items, self._stamp
        )


@dataclass(frozen=True)
class _PosedPieces:
    """The robot's pieces for one arm configuration, in the base frame."""

    keep: np.ndarray  # indices into robot.pieces, those that can be closest
    rotations: np.ndarray  # (K, 3, 3)
    translations: np.ndarray  # (K, 3)
    points: np.ndarray  # (P, 2) the kept pieces' vertices projected on the floor
    starts: np.ndarray  # (K,) first row of each piece in `points`
    reach: float  # metres, the farthest vertex from the base's origin
    rings: np.ndarray  # (R, 2) each kept piece's 2D convex hull, counter-clockwise, in turn
    ring_starts: np.ndarray  # (K,) first row of each piece's ring in `rings`
    ring_counts: np.ndarray  # (K,) its vertices (0: a piece seen edge-on)


class WholeBodyDistance:
    """Exact whole-body signed distance between the robot and a map's obstacles (Coal).

    The pieces are posed once per arm configuration and kept, so one engine serves a run
    whose arm changes.

    Args:
        robot: the whole-body model; its convex collision pieces are used as they are.
        grid: the map, or prebuilt `ObstacleBoxes` to share between labellers.
        search_m: first search radius beyond the robot's reach, metres; widened when no
            obstacle lies that close.
        pieces: indices into `robot.pieces` to measure (default all): the distance of a part
            of the robot, such as one arm link.
    """

    def __init__(
        self,
        robot: WholeBodyRobot,
        grid: OccupancyGrid | ObstacleBoxes,
        search_m: float = 1.0,
        pieces: np.ndarray | None = None,
    ):
        self.robot = robot
        everything = np.arange(len(robot.pieces))
        self._subset = everything if pieces is None else np.asarray(pieces, dtype=np.int64)
        if len(self._subset) == 0:
            raise InputError("the whole-body distance needs at least one robot piece")
        self.obstacles = grid if isinstance(grid, ObstacleBoxes) else ObstacleBoxes(grid)
        self.search_m = float(search_m)
        if not (math.isfinite(self.search_m) and self.search_m > 0):
            raise InputError(f"the search radius search_m must be positive, got {search_m}")
        self._request = coal.DistanceRequest()
        self._request.enable_signed_distance = True
        self._result = coal.DistanceResult()
        self._geometries = [obj.geometry for obj in robot.collision_model.geometryObjects]
        self._posed = PerConfiguration(self._pose_pieces)
        self._plain = PerConfiguration(
            lambda q: self._kept_pieces(self._subset, *self._placed_shadows(q))
        )
        self._swept: dict[bytes, _PosedPieces] = {}

    def _placed_shadows(self, q) -> tuple[np.ndarray, np.ndarray, list[np.ndarray]]:
        """Placements of every piece for `q` (`robot.placements`) and each piece's hull
        vertices projected on the floor, `(N_i, 2)` metres in the base frame."""
        rotations, translations = self.robot.placements(q)
        shadows = [
            (piece.vertices @ r.T + t)[:, :2]
            for piece, r, t in zip(self.robot.pieces, rotations, translations, strict=True)
        ]
        return rotations, translations, shadows

    @staticmethod
    def _kept_pieces(keep, rotations, translations, shadows, rings=True) -> _PosedPieces:
        """The pieces `keep` of one configuration, ready for the branch-and-bound; without
        `rings` (a configuration measured once) their shadows' hulls are not made, and the
        pairs' bounds stay the bounding boxes'."""
        points = [shadows[i] for i in keep]
        flat = np.concatenate(points)
        rings = convex_polygons_2d(points) if rings else [np.empty((0, 2)) for _ in points]
        counts = np.array([len(r) for r in rings], np.int64)
        return _PosedPieces(
            keep=keep,
            rotations=rotations[keep],
            translations=translations[keep],
            points=flat,
            starts=np.cumsum([0] + [len(p) for p in points[:-1]]),
            reach=float(np.hypot(flat[:, 0], flat[:, 1]).max()),
            rings=np.concatenate([np.empty((0, 2)), *rings]),
            ring_starts=np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64),
            ring_counts=counts,
        )

    def _pose_pieces(self, q: np.ndarray) -> _PosedPieces:
        rotations, translations, shadows = self._placed_shadows(q)
        boxes = np.array([np.r_[p.min(axis=0), p.max(axis=0)] for p in shadows])
        rings = convex_polygons_2d(shadows)
        rectangles = [i for i, ring in enumerate(rings) if is_axis_aligned_rectangle(ring)]

        def covered(i: int) -> bool:
            # Inside another piece's rectangular shadow: never the closest to a vertical prism.
            for j in rectangles:
                if j not in subset:
                    continue
                inside = np.all(boxes[i, :2] >= boxes[j, :2]) and np.all(
                    boxes[i, 2:] <= boxes[j, 2:]
                )
                same = np.array_equal(boxes[i], boxes[j])
                if j != i and inside and (not same or j < i):
                    return True
            return False

        subset = set(self._subset.tolist())
        keep = np.array([i for i in self._subset.tolist() if not covered(i)])
        return self._kept_pieces(keep, rotations, translations, shadows)

    def distance(self, poses: np.ndarray, q) -> WholeBodyDistanceResult:
        """Exact signed distances for base poses with one arm configuration.

        Args:
            poses: `(N, 3)` world `x, y` metres, `theta` radians.
            q: `(6,)` radians.
        """
        posed, poses = self._posed_for(poses, q)
        n = len(poses)
        distance = np.empty(n)
        gradient = np.zeros((n, 3))
        p_robot = np.zeros((n, 3))
        p_obstacle = np.zeros((n, 3))
        for k, (x, y, theta) in enumerate(poses.tolist()):
            distance[k], gradient[k], p_robot[k], p_obstacle[k] = self._pose_distance(
                posed, x, y, theta
            )
        return WholeBodyDistanceResult(distance, gradient, p_robot, p_obstacle)

    def distances(self, poses: np.ndarray, q) -> np.ndarray:
        """`(N,)` metres: `distance(poses, q).distance`, without the gradients and witness
        points (cheaper: what a collision check needs)."""
        posed, poses = self._posed_for(poses, q)
        return np.array([self._pose_clearance(posed, *pose) for pose in poses.tolist()])

    def measure(self, q, swept: bool = False) -> Callable[[float, float, float], float]:
        """The exact distance (metres) at one base pose `(x, y, theta)` for the arm
        configuration `q (6,)` (`swept`: the least over the configurations `(K, 6)`), as a
        function with the pieces posed once: what a check that measures one pose at a time
        calls."""
        if swept:
            self.swept(np.empty((0, 3)), q)  # poses the set's pieces and keeps them
            posed = self._swept[np.atleast_2d(np.asarray(q, dtype=float)).tobytes()]
        else:
            posed = self._posed(self.robot.validate_q(q))

        def at(x: float, y: float, theta: float) -> float:
            return self._pose_clearance(posed, x, y, theta)

        return at

    def _posed_for(self, poses, q) -> tuple[_PosedPieces, np.ndarray]:
        """The pieces of `q` as measuring `poses` at once needs them, and the poses checked."""
        q = self.robot.validate_q(q)
        poses = as_poses(poses)
        if len(poses) >= PRUNE_FROM_POSES or configuration_key(q) in self._posed:
            return self._posed(q), poses
        # A configuration seen at a pose or two (a moving arm's): pruning the covered
        # pieces would cost more than measuring them.
        return self._plain(q), poses

    def swept(self, poses: np.ndarray, configurations: np.ndarray) -> np.ndarray:
        """`(N,)` metres: at each base pose `(N, 3)`, the least exact signed distance over the
        arm configurations `(K, 6)`: the distance of the robot whose arm may have any of them
        there (a swept footprint). One branch-and-bound over the pieces of all of them, so it
        costs about one call, not `K`; the pieces are posed once per set and kept."""
        qs = np.atleast_2d(np.asarray(configurations, dtype=float))
        key = qs.tobytes()
        posed = self._swept.get(key)
        if posed is None:
            # Posed without pruning covered pieces: each configuration of a sweep is used in
            # one set only, and pruning costs more than it saves there.
            parts = [self._plain(self.robot.validate_q(q)) for q in qs]
            points = [p.points for p in parts]
            offsets = np.cumsum([0] + [len(p) for p in points[:-1]])
            ring_offsets = np.cumsum([0] + [len(p.rings) for p in parts[:-1]])
            posed = self._swept[key] = _PosedPieces(
                keep=np.concatenate([p.keep for p in parts]),
                rotations=np.concatenate([p.rotations for p in parts]),
                translations=np.concatenate([p.translations for p in parts]),
                points=np.concatenate(points),
                starts=np.concatenate([p.starts + o for p, o in zip(parts, offsets, strict=True)]),
                reach=max(p.reach for p in parts),
                rings=np.concatenate([p.rings for p in parts]),
                ring_starts=np.concatenate(
                    [p.ring_starts + o for p, o in zip(parts, ring_offsets, strict=True)]
                ),
                ring_counts=np.concatenate([p.ring_counts for p in parts]),
            )
        poses = as_poses(poses)
        return np.array([self._pose_clearance(posed, *pose) for pose in poses.tolist()])

    def along(self, poses: np.ndarray, arm: np.ndarray) -> WholeBodyDistanceResult:
        """Exact signed distances of base poses, each with its own arm configuration.

        Args:
            poses: `(N, 3)` world `x, y` metres, `theta` radians.
            arm: `(N, 6)` radians, the configuration at each pose.
        """
        poses = as_poses(poses)
        arm = np.atleast_2d(np.asarray(arm, dtype=float))
        if len(arm) != len(poses):
            raise InputError(
                f"{len(poses)} poses need {len(poses)} arm configurations, not {len(arm)}"
            )
        n = len(poses)
        out = WholeBodyDistanceResult(
            np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
        )
        if n == 0:
            return out
        for q, rows in group_by_configuration(arm):
            part = self.distance(poses[rows], q)
            for name in ("distance", "gradient", "robot_point", "obstacle_point"):
                getattr(out, name)[rows] = getattr(part, name)
        return out

    def moving(self, pose, configurations: np.ndarray) -> np.ndarray:
        """`(M,)` exact signed distances (metres) at one base pose `(3,)` for arm
        configurations `(M, 6)` each seen once, as along an arm motion: the pieces are posed
        without the pruning of covered pieces (which pays off only for a configuration used
        at many poses) and are not kept."""
        x, y, theta = (float(v) for v in np.asarray(pose, dtype=float))
        out = np.empty(len(configurations))
        for k, q in enumerate(np.atleast_2d(configurations)):
            posed = self._kept_pieces(self._subset, *self._placed_shadows(q), rings=False)
            out[k] = self._pose_clearance(posed, x, y, theta)
        return out

    def _pose_distance(self, posed: _PosedPieces, x: float, y: float, theta: float):
        """`(distance, gradient, robot point, obstacle point)` at one base pose."""
        rot2 = rotation(theta)
        world = posed.points @ rot2.T
        lo = np.minimum.reduceat(world, posed.starts, axis=0) + (x, y)
        hi = np.maximum.reduceat(world, posed.starts, axis=0) + (x, y)
        radius = self.search_m
        while True:
            candidates = self.obstacles.near(x, y, posed.reach + radius)
            best = self._branch_and_bound(posed, x, y, rot2, lo, hi, candidates)
            if best is not None and (best[0] <= radius or len(candidates) == len(self.obstacles)):
                return best
            if best is None and len(candidates) == len(self.obstacles):
                inf = np.inf
                return inf, np.zeros(3), np.full(3, np.nan), np.full(3, np.nan)
            radius *= 4.0

    def _branch_and_bound(self, posed, x, y, rot2, lo, hi, candidates):
        if len(candidates) == 0:
            return None
        boxes = self.obstacles.boxes[candidates]
        # Gap between the 2D bounding boxes: a lower bound of the distance when positive, and
        # minus the smaller overlap (a bound on the penetration depth) when they overlap.
        gap_x = np.maximum(boxes[None, :, 0] - hi[:, None, 0], lo[:, None, 0] - boxes[None, :, 2])
        gap_y = np.maximum(boxes[None, :, 1] - hi[:, None, 1], lo[:, None, 1] - boxes[None, :, 3])
        bound = np.where(
            (gap_x < 0) & (gap_y < 0),
            np.maximum(gap_x, gap_y),
            np.hypot(np.maximum(gap_x, 0), np.maximum(gap_y, 0)),
        )
        bound -= _BOUND_SLACK
        order = np.argsort(bound, axis=None)
        rot3 = np.eye(3)
        rot3[:2, :2] = rot2
        offset = np.array([x, y, 0.0])
        best = None
        result = self._result
        for flat in order:
            piece, box = divmod(int(flat), len(candidates))
            if best is not None and bound.flat[flat] > best[0]:
                break
            d = self._pair_distance(posed, piece, candidates[box], rot3, offset)
            if best is None or d < best[0]:
                p1 = np.array(result.getNearestPoint1())
                p2 = np.array(result.getNearestPoint2())
                normal = np.array(result.normal)
                # Moving the base by delta changes d by -normal . delta (normal: robot -> box).
                lever = p1[:2] - (x, y)
                grad = np.array(
                    [-normal[0], -normal[1], -(normal[1] * lever[0] - normal[0] * lever[1])]
                )
                best = (d, grad, p1, p2)
        return best

    def _pose_clearance(self, posed: _PosedPieces, x: float, y: float, theta: float) -> float:
        """The distance alone at one base pose (`_pose_distance`'s first value): the same
        branch-and-bound, its boxes and bounds found in compiled code, its pairs taken least
        bound first without sorting them all, and each bound tightened to the 2D distance of
        the piece's ring where that separates it from the box (`distance_bounds`)."""
        cos_t, sin_t = math.cos(theta), math.sin(theta)
        rot3 = np.array([[cos_t, -sin_t, 0.0], [sin_t, cos_t, 0.0], [0.0, 0.0, 1.0]])
        offset = np.array([x, y, 0.0])
        radius = self.search_m
        while True:
            candidates = self.obstacles.near_sorted(x, y, posed.reach + radius)
            best = None
            if len(candidates):
                bound = _pair_bounds(
                    posed.points,
                    posed.starts,
                    cos_t,
                    sin_t,
                    x,
                    y,
                    self.obstacles.boxes,
                    candidates,
                    _BOUND_SLACK,
                )
                refined = np.zeros(len(bound), np.bool_)
                for _ in range(len(bound)):
                    flat, least = _take_least(
                        bound,
                        refined,
                        posed.rings,
                        posed.ring_starts,
                        posed.ring_counts,
                        cos_t,
                        sin_t,
                        x,
                        y,
                        self.obstacles.boxes,
                        candidates,
                        _BOUND_SLACK,
                    )
                    if flat < 0 or (best is not None and least > best):
                        break
                    piece, box = divmod(int(flat), len(candidates))
                    d = self._pair_distance(posed, piece, candidates[box], rot3, offset)
                    best = d if best is None else min(best, d)
            if best is not None and (best <= radius or len(candidates) == len(self.obstacles)):
                return best
            if best is None and len(candidates) == len(self.obstacles):
                return np.inf
            radius *= 4.0

    def _pair_distance(self, posed, piece: int, box: int, rot3, offset) -> float:
        """Coal's signed distance between a posed piece (base rotation `rot3`, translation
        `offset`) and an obstacle box; its witnesses stay in `self._result`."""
        tf = coal.Transform3s(
            rot3 @ posed.rotations[piece], rot3 @ posed.translations[piece] + offset
        )
        self._result.clear()
        return coal.distance(
            self._geometries[posed.keep[piece]],
            tf,
            self.obstacles.geometries[box],
            self.obstacles.transforms[box],
            self._request,
            self._result,
        )
