"""A planned run on disk: `trajectory.csv`, `run.json` (config, map, metrics), pictures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from npfield_wb.csv_files import read_numeric_csv
from npfield_wb.errors import InputError
from npfield_wb.json_files import read_json

TRAJECTORY_COLUMNS = (
    "t",
    "x",
    "y",
    "theta",
    "v",
    "q1",
    "q2",
    "q3",
    "q4",
    "q5",
    "q6",
    "u1",
    "u2",
    "clearance_m",
)


def write_run(folder: str | Path, run, meta: dict) -> Path:
    """Write a run: `trajectory.csv` (one row per control step) and `run.json` (with the
    run's arm motions, `reconfigurations`, and its map changes, `map_updates`)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    with (folder / "trajectory.csv").open("w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(TRAJECTORY_COLUMNS)
        for k in range(len(run.times)):
            x, y, v, theta = run.states[k]
            row = [run.times[k], x, y, theta, v, *run.arm[k], *run.controls[k], run.clearance_m[k]]
            writer.writerow([f"{float(value):.9g}" for value in row])
    np.savetxt(
        folder / "global_path.csv", run.global_path, delimiter=",", header="x,y", comments=""
    )
    (folder / "run.json").write_text(
        json.dumps(
            {
                **meta,
                "metrics": run.metrics(),
                "reconfigurations": run.reconfigurations,
                "map_updates": run.map_updates,
            },
            indent=2,
        )
        + "\n"
    )
    return folder


def read_trajectory(folder: str | Path) -> dict[str, np.ndarray]:
    """Columns of a run's `trajectory.csv` as arrays, `(T,)` each."""
    path = Path(folder) / "trajectory.csv"
    if not path.is_file():
        raise InputError(f"{folder}: no trajectory.csv (not a run directory)")
    header, data = read_numeric_csv(
        path, "run trajectory", required=TRAJECTORY_COLUMNS[:11], finite=False
    )
    return {name: data[:, k] for k, name in enumerate(header)}


def read_run_meta(folder: str | Path) -> dict:
    """`run.json` of a run directory."""
    return read_json(folder, "run.json", "run")


def read_run_map(folder: str | Path):
    """The map a run was planned on, as its `run.json` names it (generated seed or file)."""
    from npfield_wb.maps.load import load_map
    from npfield_wb.sim.scenarios import generated_scenario

    ref = read_run_meta(folder).get("map", {})
    if "generated" in ref:
        grid = generated_scenario(int(ref["generated"])).grid
    elif "file" in ref:
        grid = load_map(ref["file"], ref.get("resolution"))
    else:
        raise InputError(f"{folder}/run.json names no map")
    return grid.closed(1) if ref.get("closed_edge") else grid


def read_global_path(folder: str | Path) -> np.ndarray:
    """`(K, 2)` metres, the run's global path."""
    path = Path(folder) / "global_path.csv"
    if not path.exists():
        return np.empty((0, 2))
    return np.atleast_2d(np.loadtxt(path, delimiter=",", skiprows=1))
