"""A dataset on disk: shards made by worker processes, a manifest, resume and verification.

A manifest records the config, the library version and every finished shard's checksum;
generation resumes from it after an interruption.
"""

from __future__ import annotations

import hashlib
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

import numpy as np

from npfield_wb import __version__
from npfield_wb.errors import InputError
from npfield_wb.files import write_atomic, write_json_atomic
from npfield_wb.json_files import read_json
from npfield_wb.learning.dataset import DatasetConfig, ShardMaker, file_digest, shard_name
from npfield_wb.learning.shard_io import read_npz, sha256_of, shard_samples, write_npz
from npfield_wb.maps.load import load_map

MANIFEST = "manifest.json"
FORMAT_VERSION = 1


_WORKER: ShardMaker | None = None


def _init_worker(config_dict: dict) -> None:
    global _WORKER  # one model per worker process, built once
    _WORKER = ShardMaker(DatasetConfig.from_dict(config_dict))


def _make_shard(index: int, folder: str) -> tuple[int, str, int]:
    arrays = _WORKER.make(index)
    name = shard_name(index)
    digest = write_npz(Path(folder) / name, arrays)
    return index, digest, len(arrays["label"])


def _manifest_for(config: DatasetConfig) -> dict:
    return {
        "format_version": FORMAT_VERSION,
        "library_version": __version__,
        "config": config.to_dict(),
        "config_hash": config.content_hash(),
        "map_file_sha256": {f: file_digest(f) for f in config.map_files},
        "shards": {},
    }


def read_manifest(folder: Path) -> dict:
    """The manifest of the dataset in `folder`, checked: its format, a config that
    `DatasetConfig` takes, a config hash and a shard table."""
    manifest = read_json(folder, MANIFEST, "dataset")
    path = Path(folder) / MANIFEST
    if manifest.get("format_version") != FORMAT_VERSION:
        raise InputError(
            f"{path}: dataset format {manifest.get('format_version')!r}, this library reads "
            f"format {FORMAT_VERSION}"
        )
    try:
        DatasetConfig.from_dict(manifest["config"])
        shards = manifest["shards"]
        if not isinstance(manifest["config_hash"], str) or not all(
            isinstance(e["sha256"], str) and isinstance(e["samples"], int) for e in shards.values()
        ):
            raise TypeError("a shard entry or the config hash has the wrong type")
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        detail = f"no {exc}" if isinstance(exc, KeyError) else str(exc)
        raise InputError(f"{path}: not a valid dataset manifest ({detail})") from None
    return manifest


def generate_dataset(
    config: DatasetConfig,
    folder: str | Path,
    workers: int = 1,
    resume: bool = False,
    progress=None,
    ray: str | None = None,
) -> dict:
    """Generate (or finish) a dataset in `folder`.

    Shards already listed in the manifest with a matching checksum are kept; a shard file that
    finished but was not yet recorded (an interruption between the two) is checked and recorded;
    partial temporary files are removed. Killing the process at any point loses at most the
    shards being made.

    Args:
        config: what to generate.
        folder: output directory.
        workers: processes making shards in parallel.
        resume: continue a dataset in a non-empty folder (its config must match).
        progress: optional callable advanced by one per finished shard.
        ray: make each shard as a Ray task (`learning.ray_shards`) instead of in `workers`
            processes: `local` starts a Ray on this machine, `auto` or `ray://host:port`
            joins a cluster. The shards come back through Ray's object store and this process
            writes them, so the workers need no shared file system.

    Returns:
        The manifest.
    """
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    manifest_path = folder / MANIFEST
    if manifest_path.exists():
        if not resume:
            raise InputError(f"{folder} already holds a dataset; pass --resume to continue it")
        manifest = read_manifest(folder)
        if manifest.get("config_hash") != config.content_hash():
            raise InputError(f"{folder} holds a dataset made with another config; use a new folder")
        had = DatasetConfig.from_dict(manifest["config"]).shards
        if config.shards < had:
            raise InputError(
                f"{folder} holds a dataset of {had} shards; resuming it with {config.shards} "
                "would drop shards (give --shards of at least that, or none)"
            )
        manifest["config"] = config.to_dict()  # the shard count may grow
    else:
        for path in config.map_files:  # a file that does not read fails before anything is written
            load_map(path, config.potential.resolution)
        manifest = _manifest_for(config)
        write_json_atomic(manifest_path, manifest)
    # What a killed run was writing: a shard or a manifest never renamed into place.
    for stale in [*folder.glob("shard-*.npz.tmp*"), *folder.glob(f"{MANIFEST}.tmp*")]:
        stale.unlink()

    todo = []
    for index in range(config.shards):
        entry = manifest["shards"].get(str(index))
        path = folder / shard_name(index)
        if path.exists() and (entry is None or sha256_of(path) == entry["sha256"]):
            if entry is None:  # finished but not recorded: it was written atomically
                arrays = read_npz(path)
                manifest["shards"][str(index)] = {
                    "file": path.name,
                    "sha256": sha256_of(path),
                    "samples": len(arrays["label"]),
                }
            if progress:
                progress(1)
            continue
        todo.append(index)
    write_json_atomic(manifest_path, manifest)

    def record(index, digest, samples):
        manifest["shards"][str(index)] = {
            "file": shard_name(index),
            "sha256": digest,
            "samples": samples,
        }
        write_json_atomic(manifest_path, manifest)
        if progress:
            progress(1)

    if ray is not None:
        from npfield_wb.learning.ray_shards import make_shards_on_ray

        for index, data in make_shards_on_ray(config, todo, ray):
            write_atomic(folder / shard_name(index), data)
            record(index, hashlib.sha256(data).hexdigest(), shard_samples(data))
        return manifest
    if workers <= 1:
        _init_worker(config.to_dict())
        for index in todo:
            record(*_make_shard(index, str(folder)))
        return manifest
    pool = ProcessPoolExecutor(
        max_workers=workers, initializer=_init_worker, initargs=(config.to_dict(),)
    )
    try:
        pending = {pool.submit(_make_shard, i, str(folder)) for i in todo}
        while pending:
            done, pending = wait(pending, return_when=FIRST_COMPLETED)
            for future in done:
                record(*future.result())
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return manifest


def verify_dataset(folder: str | Path) -> dict:
    """Check every shard against the manifest; returns counts and the list of bad shards."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    config = DatasetConfig.from_dict(manifest["config"])
    bad, missing = [], []
    for index in range(config.shards):
        entry = manifest["shards"].get(str(index))
        path = folder / shard_name(index)
        if entry is None or not path.exists():
            missing.append(index)
        elif sha256_of(path) != entry["sha256"]:
            bad.append(index)
    return {"shards": config.shards, "missing": missing, "corrupt": bad}


def inspect_dataset(folder: str | Path) -> dict:
    """Summary of a dataset: sizes, label statistics and checksum verification."""
    folder = Path(folder)
    manifest = read_manifest(folder)
    check = verify_dataset(folder)
    labels, distances, bands, map_ids, arm_qs = [], [], [], set(), set()
    windows = 0
    for index in range(check["shards"]):
        if index in check["missing"] or index in check["corrupt"]:
            continue
        arrays = read_npz(folder / shard_name(index))
        labels.append(arrays["label"])
        distances.append(arrays["distance"])
        bands.append(arrays["in_band"])
        map_ids.update(str(m) for m in arrays["map_ids"])
        arm_qs.update(tuple(np.round(q, 9)) for q in arrays["arm_q"])
        windows += len(arrays["windows"])
    label = np.concatenate(labels) if labels else np.empty(0)
    distance = np.concatenate(distances) if distances else np.empty(0)
    band = np.concatenate(bands) if bands else np.empty(0, dtype=bool)

    def stats(x):
        if len(x) == 0:
            return {}
        finite = x[np.isfinite(x)]
        q = np.percentile(finite, [5, 25, 50, 75, 95]).tolist() if len(finite) else []
        return {
            "min": float(finite.min()),
            "max": float(finite.max()),
            "mean": float(finite.mean()),
            "std": float(finite.std()),
            "percentiles_5_25_50_75_95": q,
        }

    return {
        "folder": str(folder),
        "samples": len(label),
        "shards": check["shards"],
        "shards_present": check["shards"] - len(check["missing"]),
        "maps": len(map_ids),
        "windows": windows,
        "arm_configs": len(arm_qs),
        "label": stats(label),
        "distance_m": stats(distance),
        "in_band_fraction": float(band.mean()) if len(band) else 0.0,
        "collision_fraction": float((distance <= 0).mean()) if len(distance) else 0.0,
        "checksums_ok": not check["corrupt"] and not check["missing"],
        "missing_shards": check["missing"],
        "corrupt_shards": check["corrupt"],
        "config": manifest["config"],
    }


def default_workers() -> int:
    return max(1, min(len(os.sched_getaffinity(0)), 8))
