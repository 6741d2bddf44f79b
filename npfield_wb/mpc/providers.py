"""Potential providers: what the MPC adds to its tracking cost, as CasADi expressions.

A provider gives the obstacle potential `J(pose, p_k)` of a world base pose and its gradient,
with per-stage parameters `p_k` that are fixed during one optimisation (for NPField, the window's
centre and the scene bias of each stage's footprint), and computes those parameters once per
control step. The MPC enters `J` as a Gauss-Newton term, so a provider gives first derivatives
only: the solver never differentiates through the network or the spline.
"""

from __future__ import annotations

import time
from abc import ABC, abstractmethod
from dataclasses import dataclass

import casadi as ca
import numpy as np

from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.potential.export import npfunction_casadi
from npfield_wb.potential.npfield import NPField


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
        compilable: whether compiling the solver's functions pays (the MPC's `compile` setting
            is ignored otherwise).
    """

    name: str = "provider"
    compilable: bool = True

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


class FootprintImages:
    """Footprint images of arm configurations, computed once each.

    Args:
        robot: the robot.
        resolution: metres per pixel.
        size: pixels per side.
    """

    def __init__(self, robot: WholeBodyRobot, resolution: float, size: int):
        self.robot = robot
        self.resolution = resolution
        self.size = size
        self._images: dict[bytes, np.ndarray] = {}

    def __call__(self, q: np.ndarray) -> np.ndarray:
        """`(size, size)` image of configuration `q (6,)`."""
        key = np.asarray(q, dtype=float).tobytes()
        if key not in self._images:
            self._images[key] = self.robot.footprint(q).image(self.resolution, self.size)
        return self._images[key]


class NPFieldProvider(PotentialProvider):
    """The trained NPField: encoders once per step and footprint, the head inside the solver.

    The network's linear output ripples by a few units in free space, where J_o is about 0: dips
    are wells that trap the optimiser, and bumps hold a robot short of its goal. The solver sees
    a smooth `max(J - dead_zone, 0)`, `(j + sqrt(j^2 + floor^2)) / 2` with `j = J - dead_zone`;
    J_o itself is 2 at 0.18 m from contact (paper's weights, 0.1 m cells), so the dead zone
    removes only the far tail.

    The window stays where it is until the place it would go for the current pose has moved
    more than `recenter_m` away: a window that shifts every step re-encodes the same obstacles
    at a new offset, and the network's small shift-dependence then makes the field flicker
    under the solver. The encoders still run every step (the arm may have changed).

    Args:
        npfield: the trained model.
        robot: the robot whose footprints the encoder sees.
        floor: smoothing width of the clamp, potential units.
        dead_zone: potential units taken off the model's output before the clamp. With 2
            (default), 4 of 7 side-arm runs of generated scenarios 0-6 reached the goal
            against 2 with 0; without it robots stopped in free space, one 0.116 m short of
            a goal it had to reach to 0.1 m.
        recenter_m: how far the wanted window centre may drift before the window follows.
    """

    name = "npfield"

    def __init__(
        self,
        npfield: NPField,
        robot: WholeBodyRobot,
        floor: float = 0.5,
        dead_zone: float = 2.0,
        recenter_m: float = 0.5,
    ):
        self.npfield = npfield
        self.recenter_m = recenter_m
        self._window = None
        self.footprints = FootprintImages(robot, npfield.resolution, npfield.image_size)
        raw = npfunction_casadi(npfield.weights, npfield.scale)
        pose = ca.SX.sym("pose", 3)
        p = ca.SX.sym("p", 2 + raw.size1_in(1))
        local = ca.vertcat(pose[0] - p[0], pose[1] - p[1], pose[2])
        j = raw(local, p[2:]) - dead_zone
        clamped = 0.5 * (j + ca.sqrt(j**2 + floor**2))
        self._function = ca.Function(
            "npfield_potential", [pose, p], [clamped, ca.gradient(clamped, pose)]
        )

    @property
    def size(self) -> int:
        return self._function.size1_in(1)

    def function(self) -> ca.Function:
        return self._function

    def reset(self) -> None:
        self._window = None

    def step_parameters(self, grid, pose, arm) -> StepParameters:
        start = time.perf_counter()
        wanted = self.npfield.window_center(grid, pose)
        if (
            self._window is None
            or self._window[0] is not grid
            or (np.linalg.norm(wanted - self._window[1]) > self.recenter_m)
        ):
            self._window = (grid, wanted, self.npfield.window_at(grid, wanted))
        _, center, window = self._window
        # Usually one arm configuration per horizon, two around a change: encode each once.
        keys = [np.asarray(q, dtype=float).tobytes() for q in arm]
        unique = list(dict.fromkeys(keys))
        images = np.stack([self.footprints(np.frombuffer(k)) for k in unique])
        windows = np.repeat(window.blocked[None], len(unique), axis=0)
        biases = self.npfield.encode(windows, images)
        index = [unique.index(k) for k in keys]
        stage = np.hstack([np.tile(center, (len(arm), 1)), biases[index]])
        return StepParameters(stage, time.perf_counter() - start)
