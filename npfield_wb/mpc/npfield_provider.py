"""The trained NPField as the MPC's potential: encoders once per step, the head in the solver."""

from __future__ import annotations

import time

import casadi as ca
import numpy as np

from npfield_wb.footprint.configurations import configuration_key, group_by_configuration
from npfield_wb.footprint.images import FootprintImages
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.mpc.providers import PotentialProvider, StepParameters
from npfield_wb.potential.head import head_value, head_value_and_gradient
from npfield_wb.potential.npfield import NPField
from npfield_wb.potential.npfunction_casadi import npfunction_casadi

FOOTPRINT_BATCH = 64  # footprint images encoded together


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
    under the solver.

    The scene bias is the map's part plus the footprint's (`NPField.map_bias`,
    `footprint_bias`): the map encoder runs once per window, and the footprint encoder once
    per arm configuration, batched, its part kept for the run. An arm trajectory known ahead
    (`prepare`) has all its stages' footprints encoded when the run starts, so a step with a
    different footprint at every stage costs a lookup per stage (`prepare_s`, `prepared`:
    what that took).

    Args:
        npfield: the trained model.
        robot: the robot whose footprints the encoder sees.
        floor: smoothing width of the clamp, potential units.
        dead_zone: potential units taken off the model's output before the clamp, so that
            its free-space ripples hold no robot short of its goal (tuning: docs/benchmarks.md,
            "The MPC").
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
        self._window = None  # (grid, centre, window, the window's map bias)
        self._footprint_bias: dict[bytes, np.ndarray] = {}  # per arm configuration
        self.footprints = FootprintImages(
            robot, npfield.resolution, npfield.image_size, npfield.footprint_raster
        )
        self.prepare_s, self.prepared = 0.0, 0
        self.floor, self.dead_zone = floor, dead_zone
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

    # The same function as `function()`, in numpy: the head over all rows at once.
    def values_and_gradients(self, poses, params):
        local = self._local(poses, params)
        value, gradient = head_value_and_gradient(self.npfield.weights, local, params[:, 2:])
        clamped, slope = self._clamped(value)
        return clamped, (slope * self.npfield.scale)[:, None] * gradient

    def values(self, poses, params):
        local = self._local(poses, params)
        return self._clamped(head_value(self.npfield.weights, local, params[:, 2:]))[0]

    def _clamped(self, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """`(J, dJ/dj)` of network outputs `value (K,)`: scaled, less the dead zone, and
        smoothly clamped at zero, as `function()` does it."""
        j = self.npfield.scale * value - self.dead_zone
        root = np.sqrt(j**2 + self.floor**2)
        return 0.5 * (j + root), 0.5 * (1.0 + j / root)

    @staticmethod
    def _local(poses: np.ndarray, params: np.ndarray) -> np.ndarray:
        """`(K, 3)` world poses in the frame of their rows' window centres (`params[:, :2]`)."""
        return np.column_stack([poses[:, :2] - params[:, :2], poses[:, 2]])

    def reset(self) -> None:
        self._window = None

    def prepare(self, configurations: np.ndarray) -> None:
        start = time.perf_counter()
        self._encode_footprints([q for q, _ in group_by_configuration(configurations)])
        self.prepare_s += time.perf_counter() - start
        self.prepared = len(self._footprint_bias)

    def stats(self) -> dict:
        """Seconds spent encoding a moving arm's footprints ahead, and how many."""
        return {"prepare_s": self.prepare_s, "footprints_prepared": self.prepared}

    def _encode_footprints(self, configurations: list[np.ndarray]) -> None:
        """Encode the footprints of distinct `configurations` (each `(6,)`) not encoded yet."""
        new = [q for q in configurations if configuration_key(q) not in self._footprint_bias]
        for first in range(0, len(new), FOOTPRINT_BATCH):
            batch = new[first : first + FOOTPRINT_BATCH]
            biases = self.npfield.footprint_bias(self.footprints.of(batch))
            for q, bias in zip(batch, biases, strict=True):
                self._footprint_bias[configuration_key(q)] = bias

    def step_parameters(self, grid, pose, arm) -> StepParameters:
        start = time.perf_counter()
        wanted = self.npfield.window_center(grid, pose)
        if (
            self._window is None
            or self._window[0] is not grid
            or (np.linalg.norm(wanted - self._window[1]) > self.recenter_m)
        ):
            window = self.npfield.window_at(grid, wanted)
            self._window = (grid, wanted, window, self.npfield.map_bias(window.blocked[None])[0])
        _, center, _, map_bias = self._window
        groups = group_by_configuration(arm)
        self._encode_footprints([q for q, _ in groups])
        stage = np.empty((len(arm), self.size))
        stage[:, :2] = center
        for q, rows in groups:
            stage[rows, 2:] = map_bias + self._footprint_bias[configuration_key(q)]
        return StepParameters(stage, time.perf_counter() - start)
