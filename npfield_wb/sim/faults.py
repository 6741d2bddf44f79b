"""Faults injected into a closed-loop run, for the soak benchmark (`npfield-wb bench soak`).

Each run gets one fault class and a seed; `Faults` decides, step by step, what goes wrong,
and logs every injection with its step, so a benchmark can tell which fault a run met and
whether it was answered (a fallback, a stop, a replan). The classes:

- `solver`: the solver fails, at random steps and in bursts of consecutive steps;
- `provider_nan`: the potential's stage parameters hold NaN or infinity;
- `overrun`: steps that run past their budget;
- `pose_noise`: the pose the controller sees is off by noise (2 cm, 1 degree) and a drift
  that grows between localisation fixes;
- `obstacle_far` / `obstacle_near`: a box appears on the path ahead of the moving robot,
  beyond its braking distance or inside it, and goes again some seconds later;
- `arm_change`: the arm changes to another configuration without the planner being told.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.mpc.providers import PotentialProvider, StepParameters
from npfield_wb.sim.map_events import MapEvent

FAULT_CLASSES = (
    "solver",
    "provider_nan",
    "overrun",
    "pose_noise",
    "obstacle_far",
    "obstacle_near",
    "arm_change",
)


@dataclass(frozen=True)
class FaultConfig:
    """What goes wrong in one run, and how often.

    Attributes:
        kind: one of `FAULT_CLASSES`.
        seed: the run's random stream.
        rate: for `solver`, `provider_nan` and `overrun`: the share of steps that start a
            burst.
        burst: the longest burst, steps (each burst is 1 to `burst` steps long).
        noise_m: `pose_noise`: standard deviation of the position noise, metres.
        noise_rad: and of the heading noise, radians.
        drift_m_per_s: `pose_noise`: the drift's rate, metres per second, in a random
            direction, reset to zero every `fix_period_s` (a localisation fix).
        fix_period_s: see `drift_m_per_s`.
        obstacle_after_s: obstacles appear at the first step after this time at which the
            robot moves at `obstacle_speed` or faster.
        obstacle_speed: see `obstacle_after_s`, m/s.
        obstacle_size_m: side of the square box that appears.
        obstacle_for_s: the box goes again after this many seconds.
        arm_change_at_s: `arm_change`: when the arm changes.
    """

    kind: str
    seed: int = 0
    rate: float = 0.05
    burst: int = 5
    noise_m: float = 0.02
    noise_rad: float = math.radians(1.0)
    drift_m_per_s: float = 0.01
    fix_period_s: float = 2.0
    obstacle_after_s: float = 2.0
    obstacle_speed: float = 0.3
    obstacle_size_m: float = 0.3
    obstacle_for_s: float = 6.0
    arm_change_at_s: float = 3.0

    def __post_init__(self):
        if self.kind not in FAULT_CLASSES:
            raise InputError(f"unknown fault '{self.kind}' (known: {', '.join(FAULT_CLASSES)})")
        if not 0 <= self.rate <= 1 or self.burst < 1:
            raise InputError("fault rate must lie in [0, 1] and burst be at least 1")


class Faults:
    """The faults of one run. `log` holds each injection: `{"step", "fault", ...}`; `step`
    is the simulator's current step (for `FaultyPotential`)."""

    def __init__(self, config: FaultConfig):
        self.config = config
        self.log: list[dict] = []
        self.step = 0
        self._rng = np.random.default_rng(config.seed)
        self._burst_left = 0
        self._drift = np.zeros(2)
        self._drift_dir = np.zeros(2)
        self._obstacle_done = False

    def _in_burst(self, step: int, kind: str) -> bool:
        if self.config.kind != kind:
            return False
        if self._burst_left == 0 and self._rng.random() < self.config.rate:
            self._burst_left = int(self._rng.integers(1, self.config.burst + 1))
        if self._burst_left == 0:
            return False
        self._burst_left -= 1
        self.log.append({"step": step, "fault": kind})
        return True

    def solver_fault(self, step: int) -> str | None:
        """`solver` or `overrun` when this step's solve is to fail that way, else None."""
        for kind in ("solver", "overrun"):
            if self._in_burst(step, kind):
                return kind
        return None

    def parameters(self, step: int, stage: np.ndarray) -> np.ndarray:
        """The stage parameters the solver gets: NaN or inf in some, in bursts."""
        if not self._in_burst(step, "provider_nan"):
            return stage
        stage = np.array(stage, dtype=float)
        stage.flat[self._rng.integers(stage.size)] = self._rng.choice([np.nan, np.inf, -np.inf])
        return stage

    def measured(self, step: int, t: float, dt: float, state: np.ndarray) -> np.ndarray:
        """The state the controller sees of the true `state (4,)`."""
        c = self.config
        if c.kind != "pose_noise":
            return state
        if step % max(1, round(c.fix_period_s / dt)) == 0:
            self._drift[:] = 0.0
            angle = self._rng.uniform(-math.pi, math.pi)
            self._drift_dir = np.array([math.cos(angle), math.sin(angle)])
        self._drift += c.drift_m_per_s * dt * self._drift_dir
        seen = np.array(state, dtype=float)
        seen[:2] += self._rng.normal(0.0, c.noise_m, 2) + self._drift
        seen[3] += self._rng.normal(0.0, c.noise_rad)
        if step % 10 == 0:  # logged every second, not every step
            self.log.append(
                {
                    "step": step,
                    "fault": "pose_noise",
                    "offset_m": float(np.hypot(*(seen[:2] - state[:2]))),
                }
            )
        return seen

    def obstacle(
        self,
        step: int,
        t: float,
        state: np.ndarray,
        path: np.ndarray,
        braking_m: float,
        front_m: float,
    ) -> list[MapEvent]:
        """The box that appears now on `path (K, 2)` ahead of the robot, and its removal.

        `obstacle_near` places its near side `front_m` (the footprint's reach ahead of the
        base) plus half the braking distance `braking_m` ahead along the path,
        `obstacle_far` `front_m` plus the braking distance plus 1 m ahead."""
        c = self.config
        if (
            c.kind not in ("obstacle_far", "obstacle_near")
            or self._obstacle_done
            or t < c.obstacle_after_s
            or abs(state[2]) < c.obstacle_speed
        ):
            return []
        gap = 0.5 * braking_m if c.kind == "obstacle_near" else braking_m + 1.0
        ahead = front_m + gap + 0.5 * c.obstacle_size_m
        point = _point_ahead(path, state[:2], ahead)
        if point is None:
            return []
        self._obstacle_done = True
        half = 0.5 * c.obstacle_size_m
        box = (point[0] - half, point[1] - half, point[0] + half, point[1] + half)
        self.log.append(
            {
                "step": step,
                "fault": c.kind,
                "box": list(box),
                "ahead_m": ahead,
                "braking_m": braking_m,
            }
        )
        return [MapEvent(t, box), MapEvent(t + c.obstacle_for_s, box, appear=False)]


def _point_ahead(path: np.ndarray, xy: np.ndarray, distance: float) -> np.ndarray | None:
    """The point `distance` metres along `path (K, 2)` past its point nearest `xy`."""
    path = np.asarray(path, dtype=float)
    if len(path) < 2:
        return None
    segments = np.diff(path, axis=0)
    lengths = np.hypot(segments[:, 0], segments[:, 1])
    arc = np.r_[0.0, np.cumsum(lengths)]
    nearest = int(np.argmin(np.linalg.norm(path - xy, axis=1)))
    target = arc[nearest] + distance
    if target > arc[-1]:
        return None
    k = int(np.clip(np.searchsorted(arc, target) - 1, 0, len(segments) - 1))
    fraction = (target - arc[k]) / max(lengths[k], 1e-12)
    return path[k] + fraction * segments[k]


class FaultyPotential(PotentialProvider):
    """A provider whose stage parameters `faults` corrupts (`Faults.parameters`) at the step
    the simulator last told it (`Faults.step`); everything else is the wrapped provider's."""

    def __init__(self, inner: PotentialProvider, faults: Faults):
        self.inner = inner
        self.faults = faults
        self.name = inner.name

    @property
    def size(self) -> int:
        return self.inner.size

    def function(self):
        return self.inner.function()

    def values_and_gradients(self, poses, params):
        return self.inner.values_and_gradients(poses, params)

    def values(self, poses, params):
        return self.inner.values(poses, params)

    def step_parameters(self, grid, pose, arm) -> StepParameters:
        params = self.inner.step_parameters(grid, pose, arm)
        stage = self.faults.parameters(self.faults.step, params.stage)
        return dataclasses.replace(params, stage=stage)

    def update_map(self, grid) -> bool:
        return self.inner.update_map(grid)

    def prepare(self, configurations) -> None:
        self.inner.prepare(configurations)

    def stats(self) -> dict:
        return self.inner.stats()

    def reset(self) -> None:
        self.inner.reset()
