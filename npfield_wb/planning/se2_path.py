"""The SE(2) search's result: a path with its directions of travel and arm modes, or the
outcome that says why there is none."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from npfield_wb.planning.arm_modes import Reconfiguration
from npfield_wb.planning.motion_primitives import ROTATE

OUTCOMES = ("found", "no_path", "start_in_collision", "goal_in_collision", "budget")


@dataclass
class SE2Path:
    """A planned SE(2) path.

    Attributes:
        outcome: one of `OUTCOMES`.
        poses: `(K, 3)` world `x, y` metres, `theta` radians, from start to goal.
        direction: `(K,)` the direction of travel that reached each pose (`1` forward, `-1`
            reverse, `0` rotation in place; the start's is 0).
        cost: the path's cost (metres).
        expansions: nodes expanded.
        planning_s: wall-clock seconds of the search (the checker's tables excluded).
        modes: `(K,)` the arm mode at each pose (`arm_modes.CARRIED` throughout without
            arm modes).
        reconfigurations: the arm motions along the path, in order.
        limit: with the outcome `budget`, which limit ended the search: `expansions`
            (`max_expansions`) or `time` (the wall-clock budget); None otherwise.
    """

    outcome: str
    poses: np.ndarray = field(default_factory=lambda: np.empty((0, 3)))
    direction: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    cost: float = math.inf
    expansions: int = 0
    planning_s: float = 0.0
    modes: np.ndarray = field(default_factory=lambda: np.empty(0, dtype=np.int64))
    reconfigurations: tuple[Reconfiguration, ...] = ()
    limit: str | None = None

    @property
    def found(self) -> bool:
        return self.outcome == "found"

    def legs(self) -> list[slice]:
        """The path's poses driven with one arm configuration each, split at the
        reconfigurations (one slice without): a leg ends at a motion's pose, and the next
        starts at the same base pose."""
        bounds = [0, *[rc.index + 1 for rc in self.reconfigurations], len(self.poses)]
        return [slice(a, b) for a, b in itertools.pairwise(bounds)]

    @property
    def cusps(self) -> int:
        """Changes between forward and reverse travel along the path."""
        moving = self.direction[self.direction != ROTATE]
        return int(np.count_nonzero(moving[1:] != moving[:-1]))
