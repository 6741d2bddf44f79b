"""Named arm configurations and sampling of random valid ones."""

from __future__ import annotations

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.robot import WholeBodyRobot

ARM_PRESETS: dict[str, tuple[float, ...]] = {
    # Upper arm laid back over the top plate, forearm folded forward over it: inside the outline.
    "folded": (-np.pi / 2, 0.0, -2.8, np.pi / 2, 0.0, 0.0),
    # Upper arm and forearm straight ahead at shoulder height.
    "outstretched": (np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0),
    # Straight out over the robot's left side.
    "side": (np.pi, 0.0, 0.0, 0.0, 0.0, 0.0),
}
"""Arm configurations `(6,)` radians, in example-robot-data's UR5 joint order."""


def preset(name: str) -> np.ndarray:
    """The named arm configuration as `(6,) float64` radians.

    Raises:
        InputError: for an unknown name (the message lists the known ones).
    """
    try:
        return np.array(ARM_PRESETS[name], dtype=float)
    except KeyError:
        raise InputError(
            f"unknown arm pose '{name}' (known: {', '.join(sorted(ARM_PRESETS))})"
        ) from None


def sample_arm_configurations(
    robot: WholeBodyRobot, count: int, seed: int | np.random.Generator = 0, max_tries: int = 10_000
) -> np.ndarray:
    """Draw random arm configurations that are within limits and free of collision.

    Joints are drawn uniformly within their limits; a draw is kept when no arm link touches
    another link or the base (Coal, through Pinocchio's geometry model and the SRDF's
    disabled pairs) and every arm link stays above the ground margin.

    Args:
        robot: the whole-body model.
        count: number of configurations wanted.
        seed: seed or generator; the same seed gives the same configurations.
        max_tries: draws allowed per configuration wanted before giving up.

    Returns:
        `(count, 6) float64`, radians.

    Raises:
        RuntimeError: when fewer than `count` valid draws were found within the budget.
    """
    if isinstance(count, bool) or not (isinstance(count, int | np.integer) and count >= 0):
        raise InputError(f"the count of arm configurations must be an integer >= 0, got {count}")
    if not isinstance(seed, np.random.Generator) and not (
        isinstance(seed, int | float | np.integer | np.floating)
        and np.isfinite(seed)
        and int(seed) == seed
        and seed >= 0
    ):
        raise InputError(f"seed must be a non-negative integer, got {seed}")
    rng = np.random.default_rng(seed)
    found = []
    for _ in range(max_tries * max(count, 1)):
        if len(found) == count:
            break
        q = rng.uniform(robot.lower, robot.upper)
        if robot.is_valid(q):
            found.append(q)
    if len(found) < count:
        raise RuntimeError(f"found only {len(found)} of {count} valid arm configurations")
    return np.array(found).reshape(count, robot.nq)
