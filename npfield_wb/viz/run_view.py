"""A planned run in Meshcat: the scene, its playback, and a self-contained HTML page."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import meshcat
import numpy as np

from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.sim.clearance import whole_body_clearance
from npfield_wb.sim.run_files import read_global_path, read_run_map, read_trajectory
from npfield_wb.viz.meshcat_scene import RobotScene, SceneConfig


def run_scene(
    vis: meshcat.Visualizer,
    folder: str | Path,
    robot: WholeBodyRobot,
    grid: OccupancyGrid | None = None,
    config: SceneConfig | None = None,
) -> RobotScene:
    """Build the scene of the run in `folder` (the `--out` of `npfield-wb plan`) on `vis`:
    map, global path, trajectory, robot at its start, and the playback of the run with the
    arm along its schedule and the exact clearance line at every step."""
    trajectory = read_trajectory(folder)
    grid = grid if grid is not None else read_run_map(folder)
    poses = np.column_stack([trajectory["x"], trajectory["y"], trajectory["theta"]])
    arm = np.column_stack([trajectory[f"q{k}"] for k in range(1, 7)])
    states = np.column_stack([poses[:, :2], np.zeros(len(poses)), poses[:, 2]])
    exact = whole_body_clearance(robot, grid, states, arm)
    clearance = (exact.distance, exact.robot_point, exact.obstacle_point)
    scene = RobotScene(vis, robot, grid, origin=poses[0, :2], config=config)
    scene.add_path("global", read_global_path(folder), (0.12, 0.39, 0.78, 1.0))
    scene.add_path("trajectory", poses[:, :2], (0.85, 0.15, 0.1, 1.0), z=0.03)
    scene.show(scene.root, poses[0], arm[0], tuple(c[0] for c in clearance))
    scene.animate(poses, arm, clearance)
    return scene


def start_visualizer() -> meshcat.Visualizer:
    """A Meshcat server on localhost (its banner kept off our stdout, which may carry JSON)."""
    with contextlib.redirect_stdout(io.StringIO()):
        return meshcat.Visualizer()


def stop_visualizer(vis: meshcat.Visualizer) -> None:
    proc = vis.window.server_proc
    if proc is not None and proc.poll() is None:
        proc.kill()
        proc.wait()


def export_html(folder: str | Path, html: str | Path, robot: WholeBodyRobot) -> Path:
    """Write the run's scene as one HTML file that works offline (Meshcat's bundled viewer)."""
    vis = start_visualizer()
    try:
        run_scene(vis, folder, robot)
        page = vis.static_html()
    finally:
        stop_visualizer(vis)
    html = Path(html)
    html.parent.mkdir(parents=True, exist_ok=True)
    html.write_text(page)
    return html
