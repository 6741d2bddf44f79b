"""Saving and loading NPField checkpoints, with the settings they must be used with."""

from __future__ import annotations

import io
from pathlib import Path

import torch

from npfield_wb import __version__
from npfield_wb.errors import InputError
from npfield_wb.files import write_atomic
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.model import NPFieldModel
from npfield_wb.potential.model_config import ModelConfig

CHECKPOINT_FORMAT = 1


def save_checkpoint(
    path: str | Path, model: NPFieldModel, potential: PotentialConfig, **extra
) -> Path:
    """Write a checkpoint atomically: weights, model and potential settings, and `extra`."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "library_version": __version__,
        "model_config": model.config.to_dict(),
        "potential_config": potential.to_dict(),
        "state_dict": model.state_dict(),
        **extra,
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, buffer.getvalue())
    return path


def read_checkpoint(path: str | Path) -> dict:
    path = Path(path)
    try:
        payload = torch.load(path, map_location="cpu", weights_only=False)
    except FileNotFoundError:
        raise InputError(f"{path}: no such checkpoint") from None
    except Exception as exc:  # torch raises many kinds for a file that is not a checkpoint
        raise InputError(f"{path}: not a readable checkpoint ({type(exc).__name__})") from None
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise InputError(f"{path}: not an npfield-wb checkpoint of format {CHECKPOINT_FORMAT}")
    for key in ("model_config", "potential_config", "state_dict"):
        if not isinstance(payload.get(key), dict):
            raise InputError(f"{path}: the checkpoint's '{key}' is missing or not a mapping")
    return payload


def check_compatible(
    payload: dict,
    path,
    resolution: float | None = None,
    image_size: int | None = None,
    model_config: ModelConfig | None = None,
) -> None:
    """Refuse a checkpoint made for another resolution, image size or architecture."""
    config = _model_config(payload, path)
    if resolution is not None and abs(config.resolution - resolution) > 1e-12:
        raise InputError(
            f"{path}: checkpoint is for {config.resolution} m cells, not {resolution} m"
        )
    if image_size is not None and config.image_size != image_size:
        raise InputError(
            f"{path}: checkpoint is for {config.image_size}x{config.image_size} images, "
            f"not {image_size}x{image_size}"
        )
    if model_config is not None and config != model_config:
        diff = [k for k, v in model_config.to_dict().items() if payload["model_config"].get(k) != v]
        raise InputError(f"{path}: checkpoint has another architecture ({', '.join(diff)} differ)")


def load_model(
    path: str | Path, resolution: float | None = None, image_size: int | None = None
) -> tuple[NPFieldModel, PotentialConfig, dict]:
    """Load a checkpoint for inference: `(model in eval mode, potential config, payload)`."""
    payload = read_checkpoint(path)
    check_compatible(payload, path, resolution, image_size)
    try:
        model = NPFieldModel(_model_config(payload, path))
        potential = PotentialConfig.from_dict(payload["potential_config"])
    except (TypeError, ValueError, RuntimeError) as exc:
        raise InputError(f"{path}: the checkpoint's settings are not valid ({exc})") from None
    try:
        model.load_state_dict(payload["state_dict"])
    except (RuntimeError, TypeError) as exc:
        raise InputError(
            f"{path}: weights do not fit the architecture ({str(exc)[:120]})"
        ) from None
    for name, tensor in model.state_dict().items():
        if tensor.is_floating_point() and not torch.isfinite(tensor).all():
            raise InputError(f"{path}: weight '{name}' holds NaN or infinite values")
    model.eval()
    return model, potential, payload


def _model_config(payload: dict, path) -> ModelConfig:
    try:
        return ModelConfig.from_dict(payload["model_config"])
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: the checkpoint's model settings are not valid ({exc})") from None
