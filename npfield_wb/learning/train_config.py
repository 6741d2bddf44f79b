"""How the network is trained, as a config (no torch needed to read or check it)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from npfield_wb.errors import InputError, require_non_negative, require_positive
from npfield_wb.potential.model_config import ModelConfig

DEVICES = ("cpu", "cuda", "auto")


@dataclass(frozen=True)
class TrainConfig:
    """How the network is trained.

    Attributes:
        epochs: passes over the training groups.
        groups_per_batch: (window, arm) groups per step; each group's encoders run once.
        learning_rate: peak Adam learning rate (cosine decay to 5% of it).
        weight_decay: AdamW weight decay.
        reconstruction_weight: weight of the map-reconstruction cross-entropy (paper's second loss).
        gradient_weight: weight of `1 - cos` between the predicted and the exact direction of
            steepest ascent, on poses with 0 < d < 3 s.
        validation_fraction: share of shards (hence of maps) held out for validation.
        augment: turn and mirror each training group by a random element of D4 (labels stay
            exact; see `augment.py`).
        seed: seed of initialisation, shuffling and the validation split.
        threads: torch CPU threads.
        device: `cpu`, `cuda` or `auto` (cuda when available).
        model: architecture.
    """

    epochs: int = 20
    groups_per_batch: int = 32
    learning_rate: float = 2e-3
    weight_decay: float = 1e-5
    reconstruction_weight: float = 0.1
    gradient_weight: float = 0.05
    validation_fraction: float = 0.1
    augment: bool = True
    seed: int = 0
    threads: int = 2
    device: str = "cpu"
    model: ModelConfig = field(default_factory=ModelConfig)

    def __post_init__(self):
        for name in ("epochs", "groups_per_batch", "threads"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value > 0):
                raise InputError(f"training setting {name} must be a positive integer")
        require_positive(self, ("learning_rate",), "training")
        require_non_negative(
            self, ("weight_decay", "reconstruction_weight", "gradient_weight"), "training"
        )
        if not 0.0 <= self.validation_fraction < 1.0:
            raise InputError("training setting validation_fraction must lie in [0, 1)")
        if self.seed < 0:
            raise InputError("training setting seed must be a non-negative integer")
        if self.device not in DEVICES:
            raise InputError(f"unknown device '{self.device}' (known: {', '.join(DEVICES)})")

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["model"] = self.model.to_dict()
        return d

    @classmethod
    def from_dict(cls, data: dict) -> TrainConfig:
        """The config `to_dict` wrote (a checkpoint's `train_config`)."""
        known = {f.name for f in dataclasses.fields(cls)}
        values = {k: v for k, v in data.items() if k in known}
        if "model" in values:
            values["model"] = ModelConfig.from_dict(values["model"])
        return cls(**values)
