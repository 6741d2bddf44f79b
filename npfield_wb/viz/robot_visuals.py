"""The robot's visual geometry, link by link, read from the whole-robot URDF with yourdfpy."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
import trimesh
import yourdfpy

from npfield_wb.errors import NPFieldError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.se2 import homogeneous

ARM_COLOR = (0.72, 0.75, 0.78, 1.0)
"""Meshes come without a URDF material (their colours are textures): a light UR grey."""


@dataclass(frozen=True)
class LinkVisual:
    """One visual shape of a link.

    Attributes:
        link: the link's name (a Pinocchio frame).
        vertices: `(V, 3) float32` metres, in the link frame.
        faces: `(F, 3) uint32`.
        rgba: colour, each in [0, 1].
    """

    link: str
    vertices: np.ndarray
    faces: np.ndarray
    rgba: tuple[float, float, float, float]


def _shape(geometry, resolve) -> trimesh.Trimesh:
    if geometry.box is not None:
        return trimesh.creation.box(extents=geometry.box.size)
    if geometry.cylinder is not None:
        c = geometry.cylinder
        return trimesh.creation.cylinder(radius=c.radius, height=c.length, sections=32)
    if geometry.sphere is not None:
        return trimesh.creation.icosphere(radius=geometry.sphere.radius)
    mesh = trimesh.load(resolve(geometry.mesh.filename), force="mesh")
    if geometry.mesh.scale is not None:
        mesh.apply_scale(geometry.mesh.scale)
    return mesh


def load_link_visuals(robot: WholeBodyRobot) -> list[LinkVisual]:
    """Every visual of the robot's URDF as a triangle mesh in its link's frame.

    Raises:
        NPFieldError: a mesh file the URDF names cannot be found.
    """
    dirs = [Path(p) for p in robot.description.package_dirs]

    def resolve(name: str) -> str:
        if not name.startswith("package://"):
            return name
        relative = name[len("package://") :]
        for folder in dirs:
            if (folder / relative).exists():
                return str(folder / relative)
        raise NPFieldError(f"mesh {name} not found under {', '.join(map(str, dirs))}")

    urdf = yourdfpy.URDF.load(
        str(robot.description.urdf), load_meshes=False, build_scene_graph=False
    )
    colours = {m.name: m.color.rgba for m in urdf.robot.materials if m.color is not None}
    out = []
    for link in urdf.robot.links:
        for visual in link.visuals:
            mesh = _shape(visual.geometry, resolve)
            if visual.origin is not None:
                mesh.apply_transform(visual.origin)
            material = visual.material
            if material is not None and material.color is not None:
                rgba = material.color.rgba
            elif material is not None and material.name in colours:
                rgba = colours[material.name]
            else:
                rgba = ARM_COLOR
            out.append(
                LinkVisual(
                    link.name,
                    np.asarray(mesh.vertices, dtype=np.float32),
                    np.asarray(mesh.faces, dtype=np.uint32),
                    tuple(float(c) for c in rgba),
                )
            )
    return out


def link_transforms(robot: WholeBodyRobot, links: list[str], pose, q) -> dict[str, np.ndarray]:
    """World `(4, 4)` transform of each link for base pose `(x, y, theta)` and arm `q (6,)`."""
    q = robot.validate_q(q)
    pin.framesForwardKinematics(robot.model, robot.data, q)
    base = homogeneous(pose)
    out = {}
    for link in links:
        frame = robot.model.getFrameId(link)
        if frame >= robot.model.nframes:
            raise NPFieldError(f"link {link} is not a frame of the robot model")
        out[link] = base @ robot.data.oMf[frame].homogeneous
    return out
