"""Pick a potential provider by name, as the command line and the benchmarks do.

Only the `npfield` provider imports torch (for its encoders), and only when it is asked for.
"""

from __future__ import annotations

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.mpc.grid_provider import GridPotentialProvider
from npfield_wb.mpc.providers import PotentialProvider, ZeroPotential

PROVIDERS = ("npfield", "grid", "none")


def make_provider(
    name: str,
    robot: WholeBodyRobot,
    grid: OccupancyGrid,
    configurations: np.ndarray,
    model=None,
) -> PotentialProvider:
    """`npfield` (the model, default the shipped one), `grid` (exact grid potential for the
    `(K, 6)` arm configurations on `grid`) or `none` (tracking only).

    `model` is a checkpoint path (`str | Path`), an `NPField`, or None for the shipped model.
    """
    if name == "npfield":
        from npfield_wb.mpc.npfield_provider import NPFieldProvider
        from npfield_wb.potential.npfield import NPField

        npfield = model if isinstance(model, NPField) else NPField(model)
        return NPFieldProvider(npfield, robot)
    if name == "grid":
        return GridPotentialProvider(robot, grid, configurations)
    if name == "none":
        return ZeroPotential()
    raise InputError(f"unknown potential '{name}' (known: {', '.join(PROVIDERS)})")
