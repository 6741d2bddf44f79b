"""Everything a planned run leaves on disk: trajectory, metrics, run plot, clearance report."""

from __future__ import annotations

import json
from pathlib import Path

from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.sim.clearance import clearance_report
from npfield_wb.sim.closed_loop import Run
from npfield_wb.sim.run_files import read_trajectory, write_run
from npfield_wb.viz.figures import plot_clearance, plot_run


def write_run_outputs(
    folder: str | Path,
    run: Run,
    meta: dict,
    robot: WholeBodyRobot,
    grid: OccupancyGrid,
    title: str = "",
) -> dict[str, str]:
    """Write `trajectory.csv`, `global_path.csv`, `run.json`, `run.png`, and the per-part
    clearance as `clearance.json` and `clearance.png`; returns the paths written."""
    folder = Path(folder)
    write_run(folder, run, meta)
    trajectory = read_trajectory(folder)
    picture = plot_run(
        grid,
        trajectory,
        run.global_path,
        robot,
        folder / "run.png",
        title=title,
        reconfigurations=run.reconfigurations,
        plans=run.plans,
    )
    report = clearance_report(robot, grid, trajectory)
    (folder / "clearance.json").write_text(json.dumps(report) + "\n")
    chart = plot_clearance(report, folder / "clearance.png")
    return {
        "out": str(folder),
        "png": str(picture),
        "clearance_json": str(folder / "clearance.json"),
        "clearance_png": str(chart),
    }
