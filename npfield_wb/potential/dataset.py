"""Footprint-varied NPField datasets: maps x arm configurations x base poses, in shards.

Each shard is a pure function of the dataset config and its index (its random stream is
`SeedSequence([seed, index])`), so shards can be made on any machine, in any order, and the same
seed gives byte-identical files. A manifest records the config, the library version and every
finished shard's checksum; generation resumes from it after an interruption.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from npfield_wb import __version__
from npfield_wb.errors import InputError
from npfield_wb.footprint.arm_poses import ARM_PRESETS, preset, sample_arm_configurations
from npfield_wb.footprint.robot import WholeBodyRobot
from npfield_wb.json_files import read_json
from npfield_wb.maps.generate import MAP_KINDS, MapGeneratorConfig, generate_map
from npfield_wb.maps.grid import OccupancyGrid
from npfield_wb.maps.load import load_map
from npfield_wb.potential.config import PotentialConfig
from npfield_wb.potential.exact_labels import ExactLabeller
from npfield_wb.potential.grid_labels import GridLabeller
from npfield_wb.potential.sdf import sample_free_near_obstacles
from npfield_wb.potential.shard_io import read_npz, sha256_of, write_json_atomic, write_npz

MANIFEST = "manifest.json"
FORMAT_VERSION = 1
LABEL_METHODS = ("exact", "grid")


@dataclass(frozen=True)
class DatasetConfig:
    """What a dataset holds and how it is drawn.

    Attributes:
        seed: master seed.
        shards: number of shards.
        maps_per_shard: maps generated (or crops of loaded maps) per shard.
        windows_per_map: local windows cropped per map.
        arms_per_shard: arm configurations per shard (presets first, then random valid ones).
        arms_per_window: of those, how many are paired with each window.
        poses_per_arm: base poses per (window, arm) pair.
        band_fraction: share of poses whose label lies in `band` (paper: 0.8); the rest uniform.
        band: `(low, high)` J_o values counted as intermediate (the paper's "intermediate
            potential values"; J_o spans (0, w1 * pi)).
        pose_margin_m: base positions are drawn at least this far inside the window's edge.
        label: `exact` (Coal whole-body signed distance) or `grid` (footprint-max SDF).
        map_kinds: generated map kinds, taken in turn.
        map_files: map files to crop windows from, taken in turn after the generated kinds.
        map_size_m: side of generated maps, metres.
        presets: preset arm poses included in every shard.
        potential: potential settings (resolution and window size included).
    """

    seed: int = 0
    shards: int = 8
    maps_per_shard: int = 2
    windows_per_map: int = 8
    arms_per_shard: int = 8
    arms_per_window: int = 4
    poses_per_arm: int = 64
    band_fraction: float = 0.8
    band: tuple[float, float] = (1.0, 46.0)
    pose_margin_m: float = 0.5
    label: str = "exact"
    map_kinds: tuple[str, ...] = MAP_KINDS
    map_files: tuple[str, ...] = ()
    map_size_m: float = 20.0
    presets: tuple[str, ...] = tuple(ARM_PRESETS)
    potential: PotentialConfig = field(default_factory=PotentialConfig)

    def __post_init__(self):
        positive = (
            "shards",
            "maps_per_shard",
            "windows_per_map",
            "arms_per_shard",
            "arms_per_window",
            "poses_per_arm",
        )
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise InputError(f"dataset setting {name} must be positive")
        if self.arms_per_window > self.arms_per_shard:
            raise InputError("arms_per_window cannot exceed arms_per_shard")
        if not 0.0 <= self.band_fraction <= 1.0:
            raise InputError("band_fraction must lie in [0, 1]")
        if not self.band[0] < self.band[1]:
            raise InputError("band must be (low, high) with low < high")
        if self.label not in LABEL_METHODS:
            raise InputError(f"label must be one of {LABEL_METHODS}, got {self.label!r}")
        for kind in self.map_kinds:
            MapGeneratorConfig(kind=kind)
        for name in self.presets:
            preset(name)
        if not self.map_kinds and not self.map_files:
            raise InputError("a dataset needs map kinds to generate or map files to load")
        half = self.potential.window_size * self.potential.resolution / 2
        if not 0 <= self.pose_margin_m < half:
            raise InputError("pose_margin_m must be smaller than half the window")

    @property
    def map_sources(self) -> tuple[str, ...]:
        return (*(f"generated:{k}" for k in self.map_kinds), *(f"file:{f}" for f in self.map_files))

    @property
    def samples_per_shard(self) -> int:
        return (
            self.maps_per_shard * self.windows_per_map * self.arms_per_window * self.poses_per_arm
        )

    def to_dict(self) -> dict:
        d = dataclasses.asdict(self)
        d["potential"] = self.potential.to_dict()
        d["band"] = list(self.band)
        d["map_kinds"], d["map_files"], d["presets"] = (
            list(self.map_kinds),
            list(self.map_files),
            list(self.presets),
        )
        return d

    @classmethod
    def from_dict(cls, data: dict) -> DatasetConfig:
        data = dict(data)
        data["potential"] = PotentialConfig.from_dict(data["potential"])
        for key in ("band", "map_kinds", "map_files", "presets"):
            data[key] = tuple(data[key])
        return cls(**data)


def _file_digest(path: str) -> str:
    return sha256_of(Path(path))


class ShardMaker:
    """Generates shards; one per process, holding the robot model."""

    def __init__(self, config: DatasetConfig):
        self.config = config
        self.robot = WholeBodyRobot()
        self._loaded: dict[str, OccupancyGrid] = {}

    def _source_map(self, source: str, rng: np.random.Generator) -> OccupancyGrid:
        kind, _, value = source.partition(":")
        if kind == "generated":
            generator = MapGeneratorConfig(
                kind=value,
                size_m=(self.config.map_size_m, self.config.map_size_m),
                resolution=self.config.potential.resolution,
            )
            return generate_map(int(rng.integers(2**31)), generator)
        if value not in self._loaded:
            self._loaded[value] = load_map(value, self.config.potential.resolution)
        return self._loaded[value]

    def _window_centres(self, grid: OccupancyGrid, count: int, rng) -> np.ndarray:
        # Centres on free cells within 2 m of an obstacle, so that most windows hold some.
        return sample_free_near_obstacles(grid, count, rng, within_m=2.0)

    def _arms(self, rng) -> tuple[np.ndarray, list[str]]:
        c = self.config
        names = list(c.presets[: c.arms_per_shard])
        qs = [preset(n) for n in names]
        extra = c.arms_per_shard - len(qs)
        if extra:
            qs.extend(sample_arm_configurations(self.robot, extra, rng))
            names.extend(["random"] * extra)
        return np.array(qs).reshape(-1, self.robot.nq), names

    def make(self, index: int) -> dict[str, np.ndarray]:
        """All arrays of shard `index`."""
        c = self.config
        pc = c.potential
        rng = np.random.default_rng(np.random.SeedSequence([c.seed, index]))
        size, res = pc.window_size, pc.resolution
        half = size * res / 2.0 - c.pose_margin_m
        arm_q, arm_kind = self._arms(rng)
        footprints = [self.robot.footprint(q) for q in arm_q]
        footprint_images = np.array([f.image(res, size) for f in footprints], dtype=np.uint8)

        map_ids, windows, centres, window_map = [], [], [], []
        columns = {
            k: []
            for k in (
                "window_index",
                "arm_index",
                "pose",
                "distance",
                "label",
                "gradient",
                "in_band",
            )
        }
        sources = c.map_sources
        for m in range(c.maps_per_shard):
            source = sources[(index * c.maps_per_shard + m) % len(sources)]
            grid = self._source_map(source, rng)
            map_ids.append(f"{source}:{grid.name}")
            grid_labeller = GridLabeller(grid, pc)
            exact = ExactLabeller(self.robot, grid) if c.label == "exact" else None
            for centre in self._window_centres(grid, c.windows_per_map, rng):
                w = len(windows)
                windows.append(grid.window(centre, size, res).blocked.astype(np.uint8))
                centres.append(centre)
                window_map.append(m)
                for a in rng.choice(len(arm_q), size=c.arms_per_window, replace=False):
                    poses, d, grad, band = self._draw_poses(
                        rng, centre, half, arm_q[a], footprints[a], grid_labeller, exact
                    )
                    n = len(poses)
                    columns["window_index"].append(np.full(n, w, dtype=np.int32))
                    columns["arm_index"].append(np.full(n, a, dtype=np.int32))
                    local = poses.copy()
                    local[:, :2] -= centre
                    columns["pose"].append(local)
                    columns["distance"].append(d)
                    columns["label"].append(pc.potential(d))
                    columns["gradient"].append(grad)
                    columns["in_band"].append(band)
        arrays = {k: np.concatenate(v) for k, v in columns.items()}
        arrays.update(
            windows=np.array(windows, dtype=np.uint8),
            window_centers=np.array(centres),
            window_map=np.array(window_map, dtype=np.int32),
            map_ids=np.array(map_ids),
            footprints=footprint_images,
            arm_q=arm_q,
            arm_kind=np.array(arm_kind),
            shard_index=np.array(index, dtype=np.int64),
        )
        return arrays

    def _label(self, poses, q, footprint, grid_labeller, exact):
        if exact is None:
            d, _ = grid_labeller.label(footprint, poses)
            return d, np.full((len(poses), 3), np.nan)
        result = exact.distance(poses, q)
        return result.distance, result.gradient

    def _draw_poses(self, rng, centre, half, q, footprint, grid_labeller, exact):
        c = self.config
        pc = c.potential
        n = c.poses_per_arm
        n_band = round(c.band_fraction * n)
        lo_d, hi_d = sorted(pc.distance_of(np.array(c.band)))  # band as distances

        def uniform(count):
            xy = centre + rng.uniform(-half, half, size=(count, 2))
            return np.column_stack([xy, rng.uniform(-np.pi, np.pi, count)])

        picked, distances, grads = [], [], []
        have = 0
        diagonal = np.sqrt(2) * grid_labeller.grid.resolution
        for _ in range(12):  # rounds of candidates; a window without obstacles fills few
            if have >= n_band:
                break
            candidates = uniform(8 * n)
            d_grid, _ = grid_labeller.label(footprint, candidates)
            # The grid is within a cell diagonal of the truth: pre-select with that slack.
            maybe = candidates[(d_grid > lo_d - diagonal) & (d_grid < hi_d + diagonal)]
            if len(maybe) == 0:
                continue
            d, g = self._label(maybe, q, footprint, grid_labeller, exact)
            keep = (d >= lo_d) & (d <= hi_d)
            take = np.flatnonzero(keep)[: n_band - have]
            picked.append(maybe[take])
            distances.append(d[take])
            grads.append(g[take])
            have += len(take)
        rest = n - have
        poses = uniform(rest)
        d, g = self._label(poses, q, footprint, grid_labeller, exact)
        picked.append(poses)
        distances.append(d)
        grads.append(g)
        band = np.r_[np.ones(have, dtype=bool), np.zeros(rest, dtype=bool)]
        return np.concatenate(picked), np.concatenate(distances), np.concatenate(grads), band


_WORKER: ShardMaker | None = None


def _init_worker(config_dict: dict) -> None:
    global _WORKER  # one model per worker process, built once
    _WORKER = ShardMaker(DatasetConfig.from_dict(config_dict))


def _make_shard(index: int, folder: str) -> tuple[int, str, int]:
    arrays = _WORKER.make(index)
    name = shard_name(index)
    digest = write_npz(Path(folder) / name, arrays)
    return index, digest, len(arrays["label"])


def shard_name(index: int) -> str:
    return f"shard-{index:05d}.npz"


def _manifest_for(config: DatasetConfig) -> dict:
    return {
        "format_version": FORMAT_VERSION,
        "library_version": __version__,
        "config": config.to_dict(),
        "config_hash": config_hash(config),
        "map_file_sha256": {f: _file_digest(f) for f in config.map_files},
        "shards": {},
    }


def config_hash(config: DatasetConfig) -> str:
    """Hash of everything that shapes a shard's content (the shard count does not)."""
    content = config.to_dict()
    del content["shards"]
    text = json.dumps(content, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def read_manifest(folder: Path) -> dict:
    return read_json(folder, MANIFEST, "dataset")


def generate_dataset(
    config: DatasetConfig, folder: str | Path, workers: int = 1, resume: bool = False, progress=None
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
        if manifest.get("config_hash") != config_hash(config):
            raise InputError(f"{folder} holds a dataset made with another config; use a new folder")
        manifest["config"] = config.to_dict()  # the shard count may grow
    else:
        manifest = _manifest_for(config)
        write_json_atomic(manifest_path, manifest)
    for stale in folder.glob("shard-*.npz.tmp*"):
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
