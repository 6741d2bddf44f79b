"""Motions of a differential-drive (skid-steered) base for the SE(2) search.

Each primitive is a short motion from the base's own frame: a straight segment, a left or right
arc (forward or in reverse), or a rotation in place. It carries its end pose, the intermediate
poses at which it is checked (at most `step_m` / `step_rad` apart, the end included), its driven
length and its direction of travel (+1 forward, -1 reverse, 0 rotation in place).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from npfield_wb.errors import InputError

FORWARD, REVERSE, ROTATE = 1, -1, 0


@dataclass(frozen=True)
class MotionPrimitive:
    """One motion, relative to the pose it starts from.

    Attributes:
        samples: `(K, 3)` relative poses `(x, y, theta)` along it, metres and radians; the
            last is the end pose.
        length_m: driven length (0 for a rotation in place).
        turn_rad: heading change (signed).
        direction: `FORWARD`, `REVERSE` or `ROTATE`.
    """

    samples: np.ndarray
    length_m: float
    turn_rad: float
    direction: int

    @property
    def end(self) -> np.ndarray:
        return self.samples[-1]


def arc_samples(length_m: float, turn_rad: float, step_m: float, step_rad: float) -> np.ndarray:
    """`(K, 3)` poses along a constant-curvature motion from the origin (the end included).

    `length_m` is signed (negative: reverse); `length_m = 0` is a rotation in place.
    """
    count = max(1, math.ceil(abs(length_m) / step_m), math.ceil(abs(turn_rad) / step_rad))
    s = np.linspace(0.0, 1.0, count + 1)[1:]
    theta = turn_rad * s
    if abs(turn_rad) < 1e-12:
        x, y = length_m * s, np.zeros_like(s)
    else:
        radius = length_m / turn_rad
        x, y = radius * np.sin(theta), radius * (1.0 - np.cos(theta))
    return np.column_stack([x, y, theta])


def diff_drive_primitives(
    step_m: float,
    turn_rad: float,
    rotate_rad: float | tuple[float, ...],
    check_m: float,
    check_rad: float,
    reverse: bool = True,
) -> list[MotionPrimitive]:
    """Straight, left and right arcs forward and in reverse, and rotations in place both ways
    (by each of `rotate_rad`).

    Args:
        step_m: driven length of the straight and arc primitives.
        turn_rad: heading change of an arc.
        rotate_rad: heading change of a rotation in place, or several.
        check_m, check_rad: the largest spacing of the checked poses.
        reverse: include the reverse motions.
    """
    rotations = np.atleast_1d(np.asarray(rotate_rad, dtype=float))
    if not (step_m > 0 and turn_rad > 0 and len(rotations) and np.all(rotations > 0)):
        raise InputError("motion primitives need positive step, turn and rotation")
    out = []
    for direction in (FORWARD, REVERSE) if reverse else (FORWARD,):
        for turn in (0.0, turn_rad, -turn_rad):
            length = direction * step_m
            # Reversing along an arc turns the heading the other way for the same wheel sense.
            heading = turn * direction
            samples = arc_samples(length, heading, check_m, check_rad)
            out.append(MotionPrimitive(samples, step_m, heading, direction))
    for rotation in rotations.tolist():
        for turn in (rotation, -rotation):
            samples = arc_samples(0.0, turn, check_m, check_rad)
            out.append(MotionPrimitive(samples, 0.0, turn, ROTATE))
    return out
