"""Potential providers: what the MPC adds to its tracking cost, as CasADi expressions.

A provider gives the obstacle potential `J(pose, p_k)` of a base pose in the local window's
frame, with per-stage parameters `p_k` that are fixed during one optimisation (the scene bias
of each stage's footprint, for NPField), and computes those parameters once per control step.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import casadi as ca
import numpy as np

from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.export import npfunction_casadi
from npfield_wb.potential.npfield import NPField


@dataclass(frozen=True)
class StepParameters:
    """What one control step hands the solver.

    Attributes:
        center: `(2,)` world metres, origin of the window frame the poses are expressed in.
        stage: `(N, n)` per-stage parameters.
        encode_s: seconds spent computing them.
    """

    center: np.ndarray
    stage: np.ndarray
    encode_s: float = 0.0


class PotentialProvider(ABC):
    """The obstacle potential the MPC sees."""

    name: str = "provider"

    @property
    @abstractmethod
    def size(self) -> int:
        """Number of per-stage parameters."""

    @abstractmethod
    def function(self) -> ca.Function:
        """`J = f(pose (3,), p (size,))`, pose in the window frame."""

    @abstractmethod
    def step_parameters(
        self, grid: OccupancyGrid, pose: np.ndarray, footprint_images: np.ndarray
    ) -> StepParameters:
        """Parameters for a step from `pose` with the footprint image of each stage `(N, S, S)`."""


class ZeroPotential(PotentialProvider):
    """No obstacles: pure tracking (for tests and free space)."""

    name = "none"

    @property
    def size(self) -> int:
        return 1

    def function(self) -> ca.Function:
        pose, p = ca.SX.sym("pose", 3), ca.SX.sym("p", 1)
        return ca.Function("zero_potential", [pose, p], [0 * p[0]])

    def step_parameters(self, grid, pose, footprint_images) -> StepParameters:
        return StepParameters(
            np.asarray(pose[:2], dtype=float), np.zeros((len(footprint_images), 1))
        )


class NPFieldProvider(PotentialProvider):
    """The trained NPField: encoders once per step and footprint, the head inside the solver.

    The network's linear output can dip below zero in free space, where J_o is about 0; such dips
    are wells that trap the optimiser, so the solver sees a smooth `max(J, 0)`,
    `(J + sqrt(J^2 + floor^2)) / 2`.

    Args:
        npfield: the trained model.
        floor: smoothing width of the clamp, potential units.
    """

    name = "npfield"

    def __init__(self, npfield: NPField, floor: float = 0.5):
        self.npfield = npfield
        raw = npfunction_casadi(npfield.weights, npfield.scale)
        pose, bias = ca.SX.sym("pose", 3), ca.SX.sym("bias", raw.size1_in(1))
        j = raw(pose, bias)
        self._function = ca.Function(
            "npfield_potential", [pose, bias], [0.5 * (j + ca.sqrt(j**2 + floor**2))]
        )

    @property
    def size(self) -> int:
        return self._function.size1_in(1)

    def function(self) -> ca.Function:
        return self._function

    def step_parameters(self, grid, pose, footprint_images) -> StepParameters:
        start = time.perf_counter()
        window = self.npfield.window(grid, pose)
        center = np.array(window.origin) + self.npfield.image_size * self.npfield.resolution / 2
        images = np.asarray(footprint_images)
        unique, index = np.unique(images.reshape(len(images), -1), axis=0, return_inverse=True)
        side = images.shape[-1]
        biases = self.npfield.encode(
            np.repeat(window.blocked[None], len(unique), axis=0), unique.reshape(-1, side, side)
        )
        return StepParameters(center, biases[index.reshape(-1)], time.perf_counter() - start)
