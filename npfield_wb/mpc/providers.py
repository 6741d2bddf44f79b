"""Potential providers: what the MPC adds to its tracking cost, as CasADi expressions.

A provider gives the obstacle potential `J(pose, p_k)` of a world base pose and its gradient,
with per-stage parameters `p_k` that are fixed during one optimisation (for NPField, the window's
centre and the scene bias of each stage's footprint), and computes those parameters once per
control step. The MPC enters `J` as a Gauss-Newton term, so a provider gives first derivatives
only: the solver never differentiates through the network or the spline.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import casadi as ca
import numpy as np

from npfield_wb.maps.grid import OccupancyGrid


@dataclass(frozen=True)
class StepParameters:
    """What one control step hands the solver.

    Attributes:
        stage: `(N, n)` per-stage parameters, stage k for the state k steps ahead.
        encode_s: seconds spent computing them.
    """

    stage: np.ndarray
    encode_s: float = 0.0


class PotentialProvider(ABC):
    """The obstacle potential the MPC sees.

    Attributes:
        name: a label.
    """

    name: str = "provider"

    @property
    @abstractmethod
    def size(self) -> int:
        """Number of per-stage parameters."""

    @abstractmethod
    def function(self) -> ca.Function:
        """`(J, dJ) = f(pose (3,), p (size,))`: potential and its gradient `(3,)`, world pose."""

    @abstractmethod
    def step_parameters(
        self, grid: OccupancyGrid, pose: np.ndarray, arm: np.ndarray
    ) -> StepParameters:
        """Parameters for a step from world `pose (3,)`, the arm of each stage given `(N, 6)`."""

    def values_and_gradients(
        self, poses: np.ndarray, params: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """`(J (K,), dJ (K, 3))`: what `function()` gives at world `poses (K, 3)`, pose k with
        the parameters `params (K, size)` row k. The MPC evaluates its stages' potential
        through this (and `values`), all stages at once. The default calls `function()`
        mapped over the rows; a provider with a faster way overrides both (NPField: the
        head's matrix products)."""
        cached = getattr(self, "_mapped", None)
        function = self.function()
        if cached is None or cached[0] is not function or cached[1] != len(poses):
            cached = self._mapped = (function, len(poses), function.map(len(poses)))
        value, gradient = cached[2](poses.T, params.T)
        return np.asarray(value).ravel(), np.asarray(gradient).T

    def values(self, poses: np.ndarray, params: np.ndarray) -> np.ndarray:
        """`(K,)` the potential alone, as `values_and_gradients` gives it."""
        return self.values_and_gradients(poses, params)[0]

    def update_map(self, grid) -> bool:
        """Take a changed map (the same shape, resolution and origin as before). Returns
        whether `function()` changed (the MPC evaluates the potential through the provider,
        so it needs nothing rebuilt either way). The default keeps nothing of the map:
        parameters come from the grid each step is given."""
        self.reset()
        return False

    def prepare(self, configurations: np.ndarray) -> None:  # noqa: B027 - optional
        """Take the arm configurations `(M, 6)` the run's stages will have, known ahead (an
        arm trajectory sampled at the control step), to compute what they need at once
        instead of during the steps. The default computes nothing ahead."""

    def stats(self) -> dict:
        """What the provider did that a run reports (tables built, start-up seconds)."""
        return {}

    def reset(self) -> None:  # noqa: B027 - most providers keep nothing between steps
        """Forget what earlier steps left behind (a new run starts)."""


class ZeroPotential(PotentialProvider):
    """No obstacles: pure tracking (for tests and free space)."""

    name = "none"

    @property
    def size(self) -> int:
        return 1

    def function(self) -> ca.Function:
        pose, p = ca.SX.sym("pose", 3), ca.SX.sym("p", 1)
        return ca.Function("zero_potential", [pose, p], [0 * p[0], ca.SX.zeros(3)])

    def step_parameters(self, grid, pose, arm) -> StepParameters:
        return StepParameters(np.zeros((len(arm), 1)))
