"""The whole-body robot: the Husky+UR5 model, its posed convex pieces and its self-collisions."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from npfield_wb.errors import InputError
from npfield_wb.footprint.compose import ARM_PREFIX
from npfield_wb.footprint.convex import (
    ConvexPiece,
    clip_below,
    convex_geometry,
    convex_polygons_2d,
    geometry_points,
    hull_of_points,
)
from npfield_wb.footprint.footprint import BaseOutline, Footprint
from npfield_wb.resources import example_robot_data_share, robots_dir

KEPT_FOOTPRINTS = 4096  # footprints a robot keeps; beyond that, the oldest is dropped


@dataclass(frozen=True)
class RobotDescription:
    """Files that describe the robot.

    Attributes:
        urdf: whole-robot URDF (default: the shipped `robots/husky_ur5.urdf`).
        srdf: SRDF listing collision pairs to ignore (default: `robots/husky_ur5.srdf`).
        package_dirs: folders against which `package://` mesh paths resolve (default: the
            installed example-robot-data `share` folder).
    """

    urdf: Path
    srdf: Path | None
    package_dirs: tuple[Path, ...]

    @classmethod
    def default(cls) -> RobotDescription:
        folder = robots_dir()
        return cls(
            urdf=folder / "husky_ur5.urdf",
            srdf=folder / "husky_ur5.srdf",
            package_dirs=(example_robot_data_share(),),
        )


class WholeBodyRobot:
    """Husky base with a UR5: forward kinematics, convex collision pieces, self-collision.

    The model is fixed-base: its root is `base_footprint` on the ground under the chassis centre,
    and its 6 joints are the arm's, in example-robot-data's order. Base poses in the world are
    SE(2) transforms applied by the callers (footprints, labels, planners).

    Args:
        description: robot files; `RobotDescription.default()` when omitted.
        ground_margin: metres, how far above the ground every arm piece must stay for a
            configuration to be valid.
    """

    def __init__(self, description: RobotDescription | None = None, ground_margin: float = 0.01):
        self.description = description or RobotDescription.default()
        urdf = str(self.description.urdf)
        dirs = [str(p) for p in self.description.package_dirs]
        self.model = pin.buildModelFromUrdf(urdf)
        self.data = self.model.createData()
        self.collision_model = pin.buildGeomFromUrdf(
            self.model, urdf, pin.COLLISION, package_dirs=dirs
        )
        self.ground_margin = float(ground_margin)

        pieces = []
        for obj in self.collision_model.geometryObjects:
            link = self.model.frames[obj.parentFrame].name
            points = geometry_points(obj.geometry, obj.meshPath, obj.meshScale)
            vertices, edges = hull_of_points(points)
            if not isinstance(obj.geometry, (coal.Box, coal.Cylinder, coal.Sphere)):
                # Meshes are replaced by their hulls once, for collision and footprint alike.
                obj.geometry = convex_geometry(vertices)
            pieces.append(ConvexPiece(obj.name, link, link.startswith(ARM_PREFIX), vertices, edges))
        self.pieces: tuple[ConvexPiece, ...] = tuple(pieces)

        self._add_self_collision_pairs()
        self.collision_data = self.collision_model.createData()

        self.joint_names: tuple[str, ...] = tuple(self.model.names[1:])
        self.lower = self.model.lowerPositionLimit.copy()
        self.upper = self.model.upperPositionLimit.copy()
        self._arm_mask = np.array([p.is_arm for p in self.pieces])
        self._base_outline = self._outline_below(None)
        self._footprints: dict[tuple, Footprint] = {}  # the latest, by configuration and height
        self._base_top = max(v[:, 2].max() for v in self._posed_base())

    @property
    def nq(self) -> int:
        """Number of arm joints (6)."""
        return self.model.nq

    def _add_self_collision_pairs(self) -> None:
        geom = self.collision_model
        geom.addAllCollisionPairs()  # skips pairs on the same joint (the rigid base, one link)
        if self.description.srdf is not None:
            pin.removeCollisionPairs(self.model, geom, str(self.description.srdf))
        parents = self.model.parents
        for k in reversed(range(len(geom.collisionPairs))):
            pair = geom.collisionPairs[k]
            ja = geom.geometryObjects[pair.first].parentJoint
            jb = geom.geometryObjects[pair.second].parentJoint
            # Bodies joined by one joint touch at that joint by construction.
            if parents[ja] == jb or parents[jb] == ja:
                geom.removeCollisionPair(pair)

    def validate_q(self, q) -> np.ndarray:
        """Check an arm configuration and return it as `(6,) float64` radians.

        Raises:
            InputError: wrong length, a non-finite value, or a joint outside its limits (the
                message names the joint).
        """
        try:
            arr = np.asarray(q, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise InputError(f"arm configuration must be {self.nq} numbers: {exc}") from None
        if arr.shape != (self.nq,):
            raise InputError(
                f"arm configuration has {arr.size} values, expected {self.nq} "
                f"({', '.join(self.joint_names)})"
            )
        for name, value, lo, hi in zip(self.joint_names, arr, self.lower, self.upper, strict=True):
            if not np.isfinite(value):
                raise InputError(f"joint {name} is {value}, not a finite angle")
            if value < lo or value > hi:
                raise InputError(
                    f"joint {name} = {value:.6g} rad is outside its limits [{lo:.6g}, {hi:.6g}]"
                )
        return arr

    def placements(self, q) -> tuple[np.ndarray, np.ndarray]:
        """Pose every convex piece for an arm configuration.

        Returns:
            `(R (P, 3, 3), t (P, 3))`: rotation and translation (metres) of each piece's
            geometry frame in `base_footprint`, in the order of `pieces`.
        """
        q = self.validate_q(q)
        pin.forwardKinematics(self.model, self.data, q)
        pin.updateGeometryPlacements(
            self.model, self.data, self.collision_model, self.collision_data
        )
        placements = self.collision_data.oMg
        rotations = np.array([m.rotation for m in placements])
        translations = np.array([m.translation for m in placements])
        return rotations, translations

    def posed_vertices(self, q) -> list[np.ndarray]:
        """Hull vertices of every piece in `base_footprint`, each `(N_i, 3)` metres."""
        rotations, translations = self.placements(q)
        return [
            p.vertices @ r.T + t
            for p, r, t in zip(self.pieces, rotations, translations, strict=True)
        ]

    def self_collisions(self, q) -> list[tuple[str, str]]:
        """Colliding pairs (link names) among the checked self-collision pairs, for `q`."""
        q = self.validate_q(q)
        pin.computeCollisions(
            self.model, self.data, self.collision_model, self.collision_data, q, False
        )
        hits = []
        for k, pair in enumerate(self.collision_model.collisionPairs):
            if self.collision_data.collisionResults[k].isCollision():
                hits.append((self.pieces[pair.first].link, self.pieces[pair.second].link))
        return hits

    def ground_clearance(self, q) -> float:
        """Lowest height (metres) reached by any arm piece for `q`."""
        posed = self.posed_vertices(q)
        return float(
            min(v[:, 2].min() for v, arm in zip(posed, self._arm_mask, strict=True) if arm)
        )

    def require_valid(self, q) -> np.ndarray:
        """`q` as `(6,) float64` if `is_valid`; else an `InputError` that says what is wrong."""
        q = self.validate_q(q)
        hits = self.self_collisions(q)
        if hits:
            first, second = hits[0]
            raise InputError(
                f"arm configuration {np.round(q, 4).tolist()} puts {first} into {second}"
            )
        lowest = self.ground_clearance(q)
        if lowest < self.ground_margin:
            raise InputError(
                f"arm configuration {np.round(q, 4).tolist()} reaches {lowest:.3f} m above the "
                f"ground, below the {self.ground_margin} m margin"
            )
        return q

    def is_valid(self, q) -> bool:
        """True when `q` is within limits, free of self-collision and above the ground margin."""
        try:
            q = self.validate_q(q)
        except InputError:
            return False
        return self.ground_clearance(q) >= self.ground_margin and not self.self_collisions(q)

    @property
    def base_outline(self) -> BaseOutline:
        """Footprint of the mobile base alone (chassis, wheels, bumpers, top plate)."""
        return self._base_outline

    def footprint(self, q, max_height: float | None = None) -> Footprint:
        """Ground projection of the whole robot for arm configuration `q`.

        Args:
            q: `(6,)` radians.
            max_height: metres; geometry above this height is ignored (an arm held over
                low obstacles). None keeps everything.

        Returns:
            The footprint in the base frame (`base_footprint`: x forward, y left).
        """
        q = self.validate_q(q)
        if max_height is not None and not (np.isfinite(max_height) and max_height > 0):
            raise InputError(f"max_height must be a positive number of metres, got {max_height}")
        key = (q.tobytes(), max_height)
        kept = self._footprints.get(key)
        if kept is None:
            kept = self._footprints[key] = self._footprint(q, max_height)
            if len(self._footprints) > KEPT_FOOTPRINTS:
                del self._footprints[next(iter(self._footprints))]  # the oldest
        return kept

    def _footprint(self, q: np.ndarray, max_height: float | None) -> Footprint:
        posed = self.posed_vertices(q)
        arm = [(v, p) for v, p in zip(posed, self.pieces, strict=True) if p.is_arm]
        base = self._base_outline
        if max_height is not None:
            arm = [(clip_below(v, p.edges, max_height), p) for v, p in arm]
            if max_height < self._base_top:
                base = self._outline_below(max_height)
        rings = convex_polygons_2d([v[:, :2] for v, _ in arm if len(v) >= 3])
        return Footprint(q, tuple(rings), base)

    def _posed_base(self) -> list[np.ndarray]:
        # The base is rigid in base_footprint: any q places it the same way.
        posed = self.posed_vertices(np.zeros(self.nq))
        return [v for v, arm in zip(posed, self._arm_mask, strict=True) if not arm]

    def _outline_below(self, max_height: float | None) -> BaseOutline:
        base = [p for p in self.pieces if not p.is_arm]
        posed = self._posed_base()
        if max_height is not None:
            posed = [clip_below(v, p.edges, max_height) for v, p in zip(posed, base, strict=True)]
        return BaseOutline(tuple(convex_polygons_2d([v[:, :2] for v in posed if len(v) >= 3])))
