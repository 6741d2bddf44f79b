"""Footprint images of arm configurations, each computed once."""

from __future__ import annotations

import numpy as np

from npfield_wb.footprint.configurations import PerConfiguration
from npfield_wb.footprint.robot import WholeBodyRobot


class FootprintImages:
    """Footprint images (`Footprint.image`) of arm configurations, computed once each.

    Args:
        robot: the robot.
        resolution: metres per pixel.
        size: pixels per side.
        raster: how cells are marked (`footprint.footprint.RASTERS`).
    """

    def __init__(self, robot: WholeBodyRobot, resolution: float, size: int, raster: str = "centre"):
        self.robot = robot
        self.resolution = resolution
        self.size = size
        self.raster = raster
        self._images = PerConfiguration(
            lambda q: robot.footprint(q).image(resolution, size, raster)
        )

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """`(size, size) bool` image of configuration `q (6,)`."""
        return self._images(q)

    def of(self, arm: np.ndarray) -> np.ndarray:
        """`(N, size, size) bool` images of the configurations `arm (N, 6)`."""
        return np.stack([self._images(q) for q in np.atleast_2d(arm)])
