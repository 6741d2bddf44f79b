"""Pick a potential provider by name, as the command line and the benchmarks do."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.grid_provider import GridPotentialProvider
from npfield_wb.mpc.providers import NPFieldProvider, PotentialProvider, ZeroPotential
from npfield_wb.potential.npfield import NPField

PROVIDERS = ("npfield", "grid", "none")


def make_provider(
    name: str,
    robot: WholeBodyRobot,
    grid: OccupancyGrid,
    configurations: np.ndarray,
    model: str | Path | NPField | None = None,
) -> PotentialProvider:
    """`npfield` (the model, default the shipped one), `grid` (exact grid potential for the
    `(K, 6)` arm configurations on `grid`) or `none` (tracking only)."""
    if name == "npfield":
        npfield = model if isinstance(model, NPField) else NPField(model)
        return NPFieldProvider(npfield, robot)
    if name == "grid":
        return GridPotentialProvider(robot, grid, configurations)
    if name == "none":
        return ZeroPotential()
    raise InputError(f"unknown potential '{name}' (known: {', '.join(PROVIDERS)})")
