"""Commands as `geometry_msgs/Twist`-shaped dicts (what a differential-drive base takes as
`cmd_vel`)."""

from __future__ import annotations

import math

from npfield_wb.errors import InputError


def twist_message(v: float, omega: float) -> dict:
    """`{"linear": {x: v, ...}, "angular": {..., z: omega}}`: forward speed `v` m/s and yaw
    rate `omega` rad/s, the rest 0.

    Raises:
        InputError: a non-finite speed or yaw rate.
    """
    if not (math.isfinite(v) and math.isfinite(omega)):
        raise InputError(f"a command must be finite, got v={v}, omega={omega}")
    return {
        "linear": {"x": float(v), "y": 0.0, "z": 0.0},
        "angular": {"x": 0.0, "y": 0.0, "z": float(omega)},
    }
