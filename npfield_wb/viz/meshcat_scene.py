"""The whole robot, the map, paths, the footprint and the clearance in Meshcat, and run playback.

Everything sits under one root node shifted so that the robot's first pose is at the origin,
where Meshcat's camera looks on opening. The obstacles are one triangle mesh of extruded
merged rectangles (a 50 m map is one object, not thousands). Objects that only some frames
show (the footprint of each arm configuration, the clearance line in its colour band) are
shrunk to nothing when hidden, since Meshcat animates transforms.
"""

from __future__ import annotations

from dataclasses import dataclass

import meshcat
import meshcat.geometry as g
import numpy as np
import trimesh
from meshcat.animation import Animation, AnimationFrameVisualizer

from npfield_wb.footprint.configurations import PerConfiguration
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.rectangles import merge_rectangles, rectangles_to_world
from npfield_wb.se2 import homogeneous
from npfield_wb.viz.robot_visuals import LinkVisual, link_transforms, load_link_visuals

ROOT = "npfield"
_HIDDEN = np.diag([1e-9, 1e-9, 1e-9, 1.0])


@dataclass(frozen=True)
class SceneConfig:
    """Look of the scene.

    Attributes:
        obstacle_height_m: height of the extruded obstacles.
        clearance_far_m: clearance drawn fully green (0 and below: red).
        clearance_bands: colours the clearance line takes between red and green.
        fps: playback frames per second (a run's control rate is 10 Hz).
        camera: where the camera starts, world-axis metres from the first pose, looking at
            it.
    """

    obstacle_height_m: float = 0.5
    clearance_far_m: float = 0.5
    clearance_bands: int = 6
    fps: float = 10.0
    camera: tuple[float, float, float] = (-2.2, 1.6, 1.8)


def _hex(rgba) -> int:
    r, gr, b = (round(255 * float(c)) for c in rgba[:3])
    return (r << 16) | (gr << 8) | b


def obstacle_mesh(grid: OccupancyGrid, height: float) -> tuple[np.ndarray, np.ndarray]:
    """Blocked cells as extruded merged rectangles: `(8K, 3) float32` vertices, `(12K, 3)`
    faces (K rectangles)."""
    world = rectangles_to_world(merge_rectangles(grid.blocked), grid.resolution, grid.origin)
    unit = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    corners = np.asarray(unit.vertices) + 0.5  # in [0, 1]^3
    lo = np.column_stack([world[:, 0], world[:, 1], np.zeros(len(world))])
    size = np.column_stack([world[:, 2] - world[:, 0], world[:, 3] - world[:, 1]])
    size = np.column_stack([size, np.full(len(world), height)])
    vertices = lo[:, None, :] + corners[None] * size[:, None, :]
    faces = np.asarray(unit.faces)[None] + 8 * np.arange(len(world))[:, None, None]
    return vertices.reshape(-1, 3).astype(np.float32), faces.reshape(-1, 3).astype(np.uint32)


def clearance_color(distance: float, far: float) -> tuple[float, float, float]:
    """Red at and below zero clearance, green at `far` metres and beyond."""
    t = float(np.clip(distance / far, 0.0, 1.0))
    return (1.0 - t, t, 0.0)


def _segment_transform(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    # Maps the unit segment (0,0,0)-(1,0,0) onto a-b.
    d = np.asarray(b, dtype=float) - np.asarray(a, dtype=float)
    length = float(np.linalg.norm(d))
    if not np.isfinite(length) or length < 1e-9:
        return _HIDDEN
    x = d / length
    helper = np.array([0.0, 0.0, 1.0]) if abs(x[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    y = np.cross(helper, x)
    y /= np.linalg.norm(y)
    z = np.cross(x, y)
    out = np.eye(4)
    out[:3, 0], out[:3, 1], out[:3, 2] = x * length, y, z
    out[:3, 3] = a
    return out


def _place(target, matrix: np.ndarray) -> None:
    """Set a transform that may scale. An animation frame keys position and rotation only, so
    there the scale goes in as a property track of its own."""
    if isinstance(target, AnimationFrameVisualizer):
        scale = np.linalg.norm(matrix[:3, :3], axis=0)
        rigid = np.eye(4)
        rigid[:3, :3] = matrix[:3, :3] / scale
        rigid[:3, 3] = matrix[:3, 3]
        target.set_transform(rigid)
        target.set_property("scale", "vector3", scale.tolist())
    else:
        target.set_transform(matrix)


class RobotScene:
    """A Meshcat scene of one map and the whole robot.

    Args:
        vis: the visualizer (a live server, or one whose scene is exported as HTML).
        robot: the robot.
        grid: the map.
        origin: `(2,)` world metres shown at the scene's origin (where the camera looks).
        config: look of the scene.
    """

    def __init__(
        self,
        vis: meshcat.Visualizer,
        robot: WholeBodyRobot,
        grid: OccupancyGrid,
        origin=(0.0, 0.0),
        config: SceneConfig | None = None,
    ):
        self.vis = vis
        self.robot = robot
        self.grid = grid
        self.config = config or SceneConfig()
        self.root = vis[ROOT]
        shift = np.eye(4)
        shift[:2, 3] = -np.asarray(origin, dtype=float)
        self.root.set_transform(shift)
        # Meshcat's camera frame is y-up and orbits the origin: (x, y, z) -> (x, z, -y).
        cx, cy, cz = self.config.camera
        vis["/Cameras/default/rotated/<object>"].set_property("position", [cx, cz, -cy])
        self.visuals: list[LinkVisual] = load_link_visuals(robot)
        self.links = sorted({v.link for v in self.visuals})
        self._footprints = PerConfiguration(self._add_footprint)
        self._add_map()
        self._add_robot()
        self._add_clearance()

    # ------------------------------------------------------------------ static content
    def _add_map(self) -> None:
        vertices, faces = obstacle_mesh(self.grid, self.config.obstacle_height_m)
        x0, y0, x1, y1 = self.grid.extent
        floor = trimesh.creation.box(extents=(x1 - x0, y1 - y0, 0.002))
        floor.apply_translation(((x0 + x1) / 2, (y0 + y1) / 2, -0.002))
        self.root["map/floor"].set_object(
            g.TriangularMeshGeometry(floor.vertices, floor.faces),
            g.MeshLambertMaterial(color=0xE8E8E8),
        )
        if len(faces):
            self.root["map/obstacles"].set_object(
                g.TriangularMeshGeometry(vertices, faces), g.MeshLambertMaterial(color=0x505A64)
            )

    def _add_robot(self) -> None:
        for k, visual in enumerate(self.visuals):
            self.root[f"robot/{visual.link}/{k}"].set_object(
                g.TriangularMeshGeometry(visual.vertices, visual.faces),
                g.MeshLambertMaterial(color=_hex(visual.rgba)),
            )

    def _add_clearance(self) -> None:
        unit = g.PointsGeometry(np.array([[0.0, 1.0], [0.0, 0.0], [0.0, 0.0]]))
        bands = self.config.clearance_bands
        for b in range(bands):
            colour = clearance_color((b + 0.5) / bands, 1.0)
            self.root[f"clearance/band{b}"].set_object(
                g.Line(unit, g.LineBasicMaterial(color=_hex(colour), linewidth=4))
            )
            self.root[f"clearance/band{b}"].set_transform(_HIDDEN)

    def add_path(self, name: str, points: np.ndarray, rgba, z: float = 0.02) -> None:
        """A polyline `(N, 2)` world metres, drawn `z` metres above the floor."""
        points = np.asarray(points, dtype=float)
        if len(points) < 2:
            return
        xyz = np.column_stack([points, np.full(len(points), z)]).T
        self.root[f"paths/{name}"].set_object(
            g.Line(g.PointsGeometry(xyz), g.LineBasicMaterial(color=_hex(rgba), linewidth=3))
        )

    def footprint_node(self, q) -> str:
        """Path of the footprint outline of configuration `q` (made on first use, hidden)."""
        return self._footprints(q)

    def _add_footprint(self, q) -> str:
        name = f"footprint/{len(self._footprints)}"
        for r, ring in enumerate(self.robot.footprint(q).rings()):
            xyz = np.column_stack([np.asarray(ring), np.full(len(ring), 0.01)]).T
            self.root[f"{name}/{r}"].set_object(
                g.LineLoop(g.PointsGeometry(xyz), g.LineBasicMaterial(color=0x1E64C8, linewidth=2))
            )
        self.root[name].set_transform(_HIDDEN)
        return name

    # ------------------------------------------------------------------ a robot state
    def show(self, target, pose, q, clearance=None) -> None:
        """Pose the robot, its footprint and the clearance line on `target` (the scene root,
        or an animation frame's root).

        Args:
            target: `self.root`, or `frame[ROOT]` inside `Animation.at_frame`.
            pose: `(3,)` world `x, y, theta`.
            q: `(6,)` arm configuration.
            clearance: `(distance m, robot point (3,), obstacle point (3,))` or None.
        """
        for link, tf in link_transforms(self.robot, self.links, pose, q).items():
            target[f"robot/{link}"].set_transform(tf)
        active = self.footprint_node(q)
        for name in self._footprints.values():
            _place(target[name], homogeneous(pose) if name == active else _HIDDEN)
        bands = self.config.clearance_bands
        band = -1
        if clearance is not None and np.isfinite(clearance[0]):
            t = np.clip(clearance[0] / self.config.clearance_far_m, 0.0, 1.0)
            band = min(int(t * bands), bands - 1)
        for b in range(bands):
            tf = _HIDDEN
            if b == band:
                tf = _segment_transform(clearance[1], clearance[2])
            _place(target[f"clearance/band{b}"], tf)

    def animation(self, poses: np.ndarray, arm: np.ndarray, clearance=None) -> Animation:
        """Playback of a run: `poses (T, 3)`, `arm (T, 6)`, and optionally the clearance
        `(distance (T,), robot points (T, 3), obstacle points (T, 3))`, one frame per step."""
        animation = Animation(default_framerate=self.config.fps)
        for k in range(len(poses)):
            with animation.at_frame(self.vis, k) as frame:
                c = None if clearance is None else tuple(part[k] for part in clearance)
                self.show(frame[ROOT], poses[k], arm[k], c)
        return animation

    def animate(self, poses: np.ndarray, arm: np.ndarray, clearance=None, play=False) -> None:
        """Send the playback of a run (see `animation`) to the viewer, paused at frame 0."""
        self.vis.set_animation(self.animation(poses, arm, clearance), play=play, repetitions=1)
