"""The repulsive potential J_o of a signed distance, and the settings it depends on."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from npfield_wb.errors import InputError
from npfield_wb.footprint.footprint import RASTERS

AGGREGATIONS = ("max", "integral")


@dataclass(frozen=True)
class PotentialConfig:
    """Settings of `J_o = w1 * (pi/2 + atan(w2 - w2 * SDF / s))`.

    The paper gives w1 = 15 and w2 = 10 but not the unit of SDF; we read it as map cells, so the
    slope peaks one cell off the obstacle border and `s` defaults to the grid resolution.

    Attributes:
        w1: potential scale (paper: 15). J_o ranges over (0, w1 * pi).
        w2: steepness (paper: 10).
        s: metres per SDF unit; None means the resolution of the grid it is used with.
        aggregation: `max` over the footprint (paper), or `integral` (an ablation).
        resolution: metres per cell of the local windows and footprint images.
        window_size: cells per side of the local windows (paper: 50 at 0.10 m).
        footprint_raster: how footprint images mark cells (`footprint.footprint.RASTERS`):
            `overlap` (a cell the footprint overlaps; the shipped model's) or `centre` (a
            cell whose centre the footprint covers, which misses thin arm links). A model is
            queried with the raster its dataset was made with; records made before the
            setting existed were made with `centre`.
    """

    w1: float = 15.0
    w2: float = 10.0
    s: float | None = None
    aggregation: str = "max"
    resolution: float = 0.10
    window_size: int = 50
    footprint_raster: str = "overlap"

    def __post_init__(self):
        for name in ("w1", "w2", "resolution"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"potential setting {name} must be positive, got {value}")
        if self.s is not None and not (math.isfinite(self.s) and self.s > 0):
            raise InputError(f"potential setting s must be positive, got {self.s}")
        if self.aggregation not in AGGREGATIONS:
            raise InputError(f"aggregation must be one of {AGGREGATIONS}, got {self.aggregation!r}")
        if self.window_size <= 0:
            raise InputError("window_size must be positive")
        if self.footprint_raster not in RASTERS:
            raise InputError(
                f"footprint_raster must be one of {RASTERS}, got {self.footprint_raster!r}"
            )

    @property
    def scale(self) -> float:
        """`s` in metres, with the default (the resolution) filled in."""
        return self.resolution if self.s is None else self.s

    @property
    def unsafe_threshold(self) -> float:
        """`w1 * pi / 2`, the value J_o takes at SDF = s (one unit off the border)."""
        return self.w1 * math.pi / 2.0

    def to_dict(self) -> dict:
        """All settings with `s` resolved, as recorded in manifests and checkpoints."""
        d = asdict(self)
        d["s"] = self.scale
        return d

    @classmethod
    def from_dict(cls, data: dict) -> PotentialConfig:
        known = {
            k: data[k]
            for k in (
                "w1",
                "w2",
                "s",
                "aggregation",
                "resolution",
                "window_size",
                "footprint_raster",
            )
            if k in data
        }
        return cls(**{"footprint_raster": "centre", **known})

    def potential(self, sdf):
        """J_o of signed distances (metres); same shape as the input."""
        return repulsive_potential(sdf, self.w1, self.w2, self.scale)

    def distance_of(self, potential):
        """Inverse of :meth:`potential`: the signed distance (metres) giving a J_o value."""
        j = np.asarray(potential, dtype=float)
        return self.scale * (self.w2 - np.tan(j / self.w1 - np.pi / 2.0)) / self.w2


def repulsive_potential(sdf, w1: float = 15.0, w2: float = 10.0, s: float = 0.10):
    """`J_o(d) = w1 * (pi/2 + atan(w2 - w2 * d / s))` for signed distances d in metres.

    Positive d is free space; J_o rises from 0 far away to `w1 * pi` deep inside obstacles.
    """
    return w1 * (np.pi / 2.0 + np.arctan(w2 - w2 * np.asarray(sdf, dtype=float) / s))
