"""Training the NPField network from a dataset directory."""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from npfield_wb.errors import InputError
from npfield_wb.learning.augment import D4Augmenter
from npfield_wb.learning.dataset import DatasetConfig, shard_name
from npfield_wb.learning.generation import read_manifest, verify_dataset
from npfield_wb.learning.shard_io import read_npz, sha256_of
from npfield_wb.learning.train_config import TrainConfig
from npfield_wb.potential.checkpoint import check_compatible, read_checkpoint, save_checkpoint
from npfield_wb.potential.model import NPFieldModel


@dataclass
class GroupedData:
    """Samples of a dataset grouped by (window, arm), all in memory.

    Attributes:
        windows: `(W, S, S) uint8`.
        footprints: `(F, S, S) uint8`.
        group_window, group_footprint: `(G,)` indices into the two.
        poses: `(G, P, 3) float32`, window frame.
        target: `(G, P) float32`, potential / (w1 pi).
        distance: `(G, P) float32`, metres.
        direction: `(G, P, 2) float32`, unit direction in which J rises fastest (or 0).
        shards: `(G,)` shard of each group.
    """

    windows: np.ndarray
    footprints: np.ndarray
    group_window: np.ndarray
    group_footprint: np.ndarray
    poses: np.ndarray
    target: np.ndarray
    distance: np.ndarray
    direction: np.ndarray
    shards: np.ndarray

    def subset(self, groups: np.ndarray) -> GroupedData:
        return dataclasses.replace(
            self,
            group_window=self.group_window[groups],
            group_footprint=self.group_footprint[groups],
            poses=self.poses[groups],
            target=self.target[groups],
            distance=self.distance[groups],
            direction=self.direction[groups],
            shards=self.shards[groups],
        )

    def __len__(self) -> int:
        return len(self.group_window)


def load_grouped(folder: str | Path) -> tuple[GroupedData, DatasetConfig, dict]:
    """Read every shard of a dataset into memory, grouped by (window, arm)."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    check = verify_dataset(folder)
    if check["corrupt"] or check["missing"]:
        raise InputError(
            f"{folder}: dataset incomplete or corrupt (missing {check['missing']}, "
            f"corrupt {check['corrupt']}); run 'dataset generate --resume'"
        )
    config = DatasetConfig.from_dict(manifest["config"])
    scale = config.potential.w1 * math.pi
    parts = {
        k: [] for k in ("windows", "footprints", "gw", "gf", "poses", "target", "d", "dir", "shard")
    }
    n_windows = n_footprints = 0
    per = config.poses_per_arm
    for index in range(config.shards):
        a = read_npz(folder / shard_name(index))
        groups = len(a["label"]) // per
        window = a["window_index"].reshape(groups, per)[:, 0]
        arm = a["arm_index"].reshape(groups, per)[:, 0]
        parts["windows"].append(a["windows"])
        parts["footprints"].append(a["footprints"])
        parts["gw"].append(window + n_windows)
        parts["gf"].append(arm + n_footprints)
        n_windows += len(a["windows"])
        n_footprints += len(a["footprints"])
        parts["poses"].append(a["pose"].reshape(groups, per, 3))
        parts["target"].append((a["label"] / scale).reshape(groups, per))
        d = a["distance"]
        parts["d"].append(d.reshape(groups, per))
        ascent = -a["gradient"][:, :2]
        norm = np.linalg.norm(ascent, axis=1, keepdims=True)
        useful = (d > 0) & (d < 3 * config.potential.scale) & (norm[:, 0] > 1e-9)
        direction = np.where(useful[:, None], ascent / np.maximum(norm, 1e-12), 0.0)
        parts["dir"].append(direction.reshape(groups, per, 2))
        parts["shard"].append(np.full(groups, index))
    data = GroupedData(
        windows=np.concatenate(parts["windows"]),
        footprints=np.concatenate(parts["footprints"]),
        group_window=np.concatenate(parts["gw"]),
        group_footprint=np.concatenate(parts["gf"]),
        poses=np.concatenate(parts["poses"]).astype(np.float32),
        target=np.concatenate(parts["target"]).astype(np.float32),
        distance=np.concatenate(parts["d"]).astype(np.float32),
        direction=np.concatenate(parts["dir"]).astype(np.float32),
        shards=np.concatenate(parts["shard"]),
    )
    return data, config, manifest


def split_by_shard(
    data: GroupedData, fraction: float, seed: int
) -> tuple[GroupedData, GroupedData]:
    """Hold out whole shards (their maps never appear in training)."""
    shards = np.unique(data.shards)
    rng = np.random.default_rng(seed)
    count = max(1, round(fraction * len(shards))) if len(shards) > 1 and fraction > 0 else 0
    held = rng.choice(shards, size=count, replace=False) if count else np.array([], dtype=int)
    val = np.isin(data.shards, held)
    return data.subset(np.flatnonzero(~val)), data.subset(np.flatnonzero(val))


def _batch(data: GroupedData, groups: np.ndarray, device):
    def tensor(x, dtype=torch.float32):
        return torch.as_tensor(x, device=device, dtype=dtype)

    return (
        tensor(data.windows[data.group_window[groups]]),
        tensor(data.footprints[data.group_footprint[groups]]),
        tensor(data.poses[groups]),
        tensor(data.target[groups]),
        tensor(data.direction[groups]),
    )


def losses(model: NPFieldModel, batch, config: TrainConfig, with_gradient: bool = True) -> dict:
    """Value MSE, reconstruction cross-entropy and gradient-direction loss of one batch."""
    maps, footprints, poses, target, direction = batch
    poses = poses.clone().requires_grad_(with_gradient and config.gradient_weight > 0)
    value, logits = model(maps, footprints, poses)
    out = {"value": F.mse_loss(value, target)}
    out["reconstruction"] = F.binary_cross_entropy_with_logits(logits, maps)
    total = out["value"] + config.reconstruction_weight * out["reconstruction"]
    if poses.requires_grad:
        (grad,) = torch.autograd.grad(value.sum(), poses, create_graph=True)
        mask = direction.abs().sum(-1) > 0
        if mask.any():
            g = grad[..., :2][mask]
            cosine = (g * direction[mask]).sum(-1) / (g.norm(dim=-1) + 1e-9)
            out["gradient"] = (1.0 - cosine).mean()
            total = total + config.gradient_weight * out["gradient"]
    out["total"] = total
    return out


def _device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name == "cuda" and not torch.cuda.is_available():
        raise InputError("--device cuda asked for, but torch sees no CUDA device")
    return torch.device(name)


def evaluate_loss(model, data: GroupedData, config: TrainConfig, device, batch_groups=64) -> dict:
    model.eval()
    totals, count = {}, 0
    for start in range(0, len(data), batch_groups):
        groups = np.arange(start, min(start + batch_groups, len(data)))
        batch = _batch(data, groups, device)
        with torch.enable_grad():
            out = losses(model, batch, config, with_gradient=True)
        for k, v in out.items():
            totals[k] = totals.get(k, 0.0) + float(v.detach()) * len(groups)
        count += len(groups)
    model.train()
    return {k: v / max(count, 1) for k, v in totals.items()}


RESUMABLE_SETTINGS = ("epochs", "threads", "device")
"""The training settings a resumed run may change; the others shape what was trained so far."""


def _check_resumed_settings(saved: dict, config: TrainConfig, epoch: int, path: Path) -> None:
    """Refuse to resume `path` (its last finished epoch `epoch`, 0-based) with settings other
    than those it was trained with, or with fewer epochs than it has trained."""
    given = config.to_dict()
    changed = sorted(
        k for k in given if k not in RESUMABLE_SETTINGS and k in saved and saved[k] != given[k]
    )
    if changed:
        parts = ", ".join(f"{k} {saved[k]!r} (given {given[k]!r})" for k in changed)
        raise InputError(
            f"{path}: was trained with {parts}; a resumed run keeps its settings (only "
            f"{', '.join(RESUMABLE_SETTINGS)} may change)"
        )
    if config.epochs < epoch + 1:
        raise InputError(
            f"{path}: has trained {epoch + 1} epochs already, more than the "
            f"{config.epochs} asked for"
        )


def train(
    dataset: str | Path,
    out: str | Path,
    config: TrainConfig | None = None,
    resume: bool = False,
    progress=None,
    log=None,
) -> dict:
    """Train (or continue training) a model; writes `out/last.pt` each epoch and `out/best.pt`.

    Args:
        dataset: dataset directory.
        out: checkpoint directory.
        config: training settings.
        resume: continue from `out/last.pt` (its settings must match).
        progress: optional `callable(steps_done, total_steps, losses)` after each step.
        log: optional `callable(str)` for a line per epoch.

    Returns:
        The training history and the paths of the checkpoints.
    """
    config = config or TrainConfig()
    out = Path(out)
    device = _device(config.device)
    torch.set_num_threads(config.threads)
    data, dataset_config, manifest = load_grouped(dataset)
    pc = dataset_config.potential
    if pc.resolution != config.model.resolution or pc.window_size != config.model.image_size:
        size, res = config.model.image_size, config.model.resolution
        raise InputError(
            f"{dataset}: dataset is {pc.window_size}x{pc.window_size} at {pc.resolution} m, "
            f"the model {size}x{size} at {res} m"
        )
    train_data, val_data = split_by_shard(data, config.validation_fraction, config.seed)
    dataset_info = {
        "folder": str(dataset),
        "config_hash": manifest["config_hash"],
        "manifest_sha256": sha256_of(Path(dataset) / "manifest.json"),
        "train_shards": sorted(set(train_data.shards.tolist())),
        "validation_shards": sorted(set(val_data.shards.tolist())),
    }

    torch.manual_seed(config.seed)
    model = NPFieldModel(config.model).to(device)
    optimiser = torch.optim.AdamW(
        model.parameters(), config.learning_rate, weight_decay=config.weight_decay
    )
    steps_per_epoch = max(1, math.ceil(len(train_data) / config.groups_per_batch))
    total_steps = config.epochs * steps_per_epoch
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser,
        lambda s: 0.05 + 0.95 * 0.5 * (1 + math.cos(math.pi * min(s, total_steps) / total_steps)),
    )
    history, start_epoch, best = [], 0, math.inf
    last = out / "last.pt"
    if resume and last.exists():
        payload = read_checkpoint(last)
        check_compatible(payload, last, model_config=config.model)
        if payload.get("dataset", {}).get("config_hash") != dataset_info["config_hash"]:
            raise InputError(f"{last}: was trained on another dataset")
        _check_resumed_settings(payload.get("train_config", {}), config, payload["epoch"], last)
        model.load_state_dict(payload["state_dict"])
        optimiser.load_state_dict(payload["optimizer"])
        schedule.load_state_dict(payload["scheduler"])
        history, start_epoch = payload["history"], payload["epoch"] + 1
        best = min((h["validation"]["value"] for h in history), default=math.inf)
        torch.set_rng_state(payload["torch_rng"])
    elif resume is False and last.exists():
        raise InputError(f"{out} already holds a training run; pass --resume to continue it")

    augmenter = D4Augmenter(config.model.image_size, config.seed) if config.augment else None
    started = time.perf_counter()
    for epoch in range(start_epoch, config.epochs):
        if augmenter is not None:
            augmenter.rng = np.random.default_rng([config.seed, epoch, 1])
        rng = np.random.default_rng([config.seed, epoch])
        order = rng.permutation(len(train_data))
        model.train()
        running = {}
        for step in range(steps_per_epoch):
            groups = order[step * config.groups_per_batch : (step + 1) * config.groups_per_batch]
            if len(groups) == 0:
                continue
            batch = _batch(train_data, groups, device)
            if augmenter is not None:
                batch = augmenter(batch)
            out_losses = losses(model, batch, config)
            optimiser.zero_grad(set_to_none=True)
            out_losses["total"].backward()
            optimiser.step()
            schedule.step()
            for k, v in out_losses.items():
                value = float(v.detach())
                running[k] = 0.9 * running.get(k, value) + 0.1 * value
            if progress is not None:
                progress(epoch * steps_per_epoch + step + 1, total_steps, running)
        validation = evaluate_loss(model, val_data, config, device) if len(val_data) else {}
        record = {
            "epoch": epoch,
            "train": running,
            "validation": validation,
            "seconds": time.perf_counter() - started,
        }
        history.append(record)
        extra = {
            "train_config": config.to_dict(),
            "dataset": dataset_info,
            "epoch": epoch,
            "history": history,
            "optimizer": optimiser.state_dict(),
            "scheduler": schedule.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }
        model.cpu()
        save_checkpoint(last, model, pc, **extra)
        score = validation.get("value", running.get("value", math.inf))
        if score < best:
            best = score
            save_checkpoint(
                out / "best.pt",
                model,
                pc,
                **{k: v for k, v in extra.items() if k not in ("optimizer", "scheduler")},
            )
        model.to(device)
        if log is not None:
            log(
                f"epoch {epoch + 1}/{config.epochs}: train {running.get('value', 0):.5f} "
                f"validation {validation.get('value', float('nan')):.5f} "
                f"gradient {validation.get('gradient', float('nan')):.3f}"
            )
    return {"history": history, "last": str(last), "best": str(out / "best.pt")}
