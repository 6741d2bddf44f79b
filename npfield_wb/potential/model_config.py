"""The network's architecture as a config (no torch needed to read or check it)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from npfield_wb.errors import InputError


@dataclass(frozen=True)
class ModelConfig:
    """Architecture of the network.

    Attributes:
        image_size: cells per side of the map window and footprint image (paper: 50).
        resolution: metres per cell (paper: 0.10).
        map_channels: channels of the map encoder's three stages.
        map_embedding: size of the map embedding.
        attention: whether the map encoder adds a self-attention stage (ViT-style positional
            embeddings) over its last feature map, as the paper does.
        coord_channels: whether the map encoder also sees each cell's window coordinates
            (CoordConv), which ties its features to the poses the head is asked about.
        footprint_channels: channels of the footprint encoder's three stages.
        footprint_embedding: size of the footprint embedding (the paper's 9 told two footprints
            apart; ours must tell many).
        footprint_squash: the footprint embedding's output layer: `layernorm`, or `tanh` as
            the map's. Footprint images differ in a few cells out of thousands, and a tanh
            there saturated to the same signs for every arm (a model trained so ignored the
            arm); a layer norm keeps the differences and never saturates.
        pose_embedding: width of the pose embedding inside the NPFunction.
        first_hidden: width of the NPFunction's first (fused) layer.
        hidden: widths of the NPFunction's hidden layers after the first.
        pose_init_scale: factor on the initial pose-embedding weights; the potential changes
            within a cell while poses are scaled to the window, so sharper initial features
            train much faster than the default initialisation.
    """

    image_size: int = 50
    resolution: float = 0.10
    map_channels: tuple[int, int, int] = (16, 32, 64)
    map_embedding: int = 128
    attention: bool = True
    footprint_channels: tuple[int, int, int] = (8, 16, 32)
    footprint_embedding: int = 32
    footprint_squash: str = "layernorm"
    pose_embedding: int = 64
    first_hidden: int = 128
    hidden: tuple[int, ...] = (32,)
    pose_init_scale: float = 8.0
    coord_channels: bool = True

    def __post_init__(self):
        if not (isinstance(self.image_size, int) and self.image_size >= 8):
            raise InputError(
                f"model image_size must be an integer of at least 8, got {self.image_size!r}"
            )
        if not (
            isinstance(self.resolution, int | float)
            and math.isfinite(self.resolution)
            and self.resolution > 0
        ):
            raise InputError(f"model resolution must be a positive number, got {self.resolution!r}")

    @property
    def half_extent(self) -> float:
        """Half the window side, metres: poses are scaled by it."""
        return self.image_size * self.resolution / 2.0

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        return {k: list(v) if isinstance(v, tuple) else v for k, v in d.items()}

    @classmethod
    def from_dict(cls, data: dict) -> ModelConfig:
        fields = {f.name for f in dataclasses.fields(cls)}
        # Checkpoints from before the setting existed used a tanh.
        data = {"footprint_squash": "tanh", **data}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise InputError(f"unknown model setting '{unknown[0]}'")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in data.items()})
