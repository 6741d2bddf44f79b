"""Convex pieces of the robot's collision geometry and what is done with them in 3D and 2D."""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import trimesh
from scipy.spatial import ConvexHull, QhullError

_CYLINDER_SEGMENTS = 32  # a multiple of 4 keeps the axis-aligned extremes of the circle exact


@dataclass(frozen=True)
class ConvexPiece:
    """One convex collision object of the robot, in the frame of its geometry.

    Attributes:
        name: Pinocchio geometry object name (`<link>_<index>`).
        link: name of the link it belongs to.
        is_arm: True for the arm's links, False for the base's.
        vertices: `(N, 3) float64`, metres, hull vertices in the geometry frame.
        edges: `(E, 2) int64`, index pairs into `vertices` of the hull's edges.
    """

    name: str
    link: str
    is_arm: bool
    vertices: np.ndarray
    edges: np.ndarray


def hull_of_points(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Convex hull of a 3D point cloud.

    Args:
        points: `(N, 3) float64`.

    Returns:
        `(vertices (V, 3), edges (E, 2))` of the hull (edges of its triangulated faces).
    """
    hull = ConvexHull(points)
    vertices = points[hull.vertices]
    remap = np.full(len(points), -1, dtype=np.int64)
    remap[hull.vertices] = np.arange(len(hull.vertices))
    tri = remap[hull.simplices]
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    edges = np.unique(np.sort(edges, axis=1), axis=0)
    return vertices, edges


def box_points(half_side: np.ndarray) -> np.ndarray:
    """`(8, 3)` corners of a box centred at the origin with the given half extents."""
    signs = np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1], indexing="ij")).reshape(3, -1).T
    return signs * np.asarray(half_side, dtype=float)


def cylinder_points(radius: float, half_length: float) -> np.ndarray:
    """`(2 * 32, 3)` points of the two end circles of a cylinder along z."""
    angles = np.linspace(0.0, 2.0 * np.pi, _CYLINDER_SEGMENTS, endpoint=False)
    ring = np.stack([radius * np.cos(angles), radius * np.sin(angles)], axis=1)
    return np.concatenate(
        [np.column_stack([ring, np.full(len(ring), z)]) for z in (-half_length, half_length)]
    )


def geometry_points(
    geometry: coal.CollisionGeometry, mesh_path: str, scale: np.ndarray
) -> np.ndarray:
    """Points whose convex hull is the (convexified) collision geometry, `(N, 3)` metres."""
    if isinstance(geometry, coal.Box):
        return box_points(geometry.halfSide)
    if isinstance(geometry, coal.Cylinder):
        return cylinder_points(geometry.radius, geometry.halfLength)
    if isinstance(geometry, coal.Sphere):
        return trimesh.creation.icosphere(subdivisions=2, radius=geometry.radius).vertices
    if mesh_path:
        mesh = trimesh.load_mesh(mesh_path, process=False)
        return np.asarray(mesh.vertices, dtype=float) * np.asarray(scale, dtype=float)
    raise TypeError(f"unsupported collision geometry {type(geometry).__name__}")


def convex_geometry(vertices: np.ndarray) -> coal.ConvexBase:
    """Coal convex shape spanned by `vertices` `(N, 3)`."""
    points = coal.StdVec_Vec3s()
    for vertex in np.asarray(vertices, dtype=float):
        points.append(vertex)
    return coal.Convex.convexHull(points, False, "")


def clip_below(vertices: np.ndarray, edges: np.ndarray, height: float) -> np.ndarray:
    """Points spanning the part of a convex polytope at or below `height`.

    Args:
        vertices: `(N, 3)` hull vertices (any frame whose z is up).
        edges: `(E, 2)` hull edges.
        height: cut height, metres.

    Returns:
        `(M, 3)` points (the kept vertices and the edges' crossings of the cut plane); empty
        when the piece lies wholly above the cut.
    """
    z = vertices[:, 2]
    below = z <= height
    if below.all():
        return vertices
    a, b = vertices[edges[:, 0]], vertices[edges[:, 1]]
    za, zb = a[:, 2], b[:, 2]
    crossing = (za - height) * (zb - height) < 0.0
    t = (height - za[crossing]) / (zb[crossing] - za[crossing])
    cuts = a[crossing] + t[:, None] * (b[crossing] - a[crossing])
    return np.concatenate([vertices[below], cuts])


def convex_polygons_2d(point_sets: list[np.ndarray]) -> list[np.ndarray]:
    """2D convex hulls of several point sets.

    Args:
        point_sets: each `(N_i, 2)` metres.

    Returns:
        One `(K_i, 2)` counter-clockwise ring (not closed) per input; `(0, 2)` where the points
        span no area (a flat piece seen edge-on).
    """
    rings = []
    for points in point_sets:
        try:
            hull = ConvexHull(points)
        except QhullError:
            rings.append(np.empty((0, 2)))
            continue
        rings.append(points[hull.vertices])  # qhull lists 2D hull vertices counter-clockwise
    return rings


def is_axis_aligned_rectangle(ring: np.ndarray) -> bool:
    """Whether a convex polygon `(K, 2)` fills its bounding box (an axis-aligned rectangle)."""
    if len(ring) < 3:
        return False
    x, y = ring[:, 0], ring[:, 1]
    area = 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))
    return bool(np.isclose(area, np.prod(ring.max(axis=0) - ring.min(axis=0))))
