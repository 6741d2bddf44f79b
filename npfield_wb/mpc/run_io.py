"""A planned run on disk: `trajectory.csv`, `run.json` (config, map, metrics), pictures."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np

from npfield_wb.errors import InputError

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
    """Write a run: `trajectory.csv` (one row per control step) and `run.json`."""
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
        json.dumps({**meta, "metrics": run.metrics()}, indent=2) + "\n"
    )
    return folder


def read_trajectory(folder: str | Path) -> dict[str, np.ndarray]:
    """Columns of a run's `trajectory.csv` as arrays."""
    path = Path(folder) / "trajectory.csv"
    try:
        with path.open(newline="") as handle:
            rows = list(csv.reader(handle))
    except FileNotFoundError:
        raise InputError(f"{folder}: no trajectory.csv (not a run directory)") from None
    header = rows[0] if rows else []
    missing = [c for c in TRAJECTORY_COLUMNS[:11] if c not in header]
    if missing:
        raise InputError(f"{path}: missing column '{missing[0]}'")
    try:
        data = np.array([[float(v) for v in row] for row in rows[1:] if row], dtype=float)
    except ValueError:
        raise InputError(f"{path}: a value is not a number") from None
    return {name: data[:, header.index(name)] for name in header}
