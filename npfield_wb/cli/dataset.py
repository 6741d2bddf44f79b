"""`npfield-wb dataset generate | inspect`: sharded, resumable NPField datasets."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

from npfield_wb.cli.common import (
    Parser,
    add_json,
    add_ray,
    config_changes,
    config_option,
    emit,
    field_default,
    floats,
)
from npfield_wb.errors import NPFieldError

NAME = "dataset"
HELP = "generate and inspect NPField datasets"
OPTIONS = {
    "shards": None,
    "maps_per_shard": None,
    "windows_per_map": None,
    "arms_per_shard": None,
    "arms_per_window": None,
    "poses_per_arm": None,
    "seed": None,
    "label": None,
    "band_fraction": None,
    "map_kinds": None,
    "map_size_m": "--map-size",
    "align_windows": "--no-align-windows",
    "footprints_in_window": "--no-footprints-in-window",
}


def add(sub) -> None:
    from npfield_wb.learning.dataset import DatasetConfig
    from npfield_wb.potential.config import PotentialConfig

    p = sub.add_parser(NAME, help=HELP)
    ds = p.add_subparsers(dest="dataset_command", required=True, parser_class=Parser)
    gen = ds.add_parser("generate", help="generate a sharded dataset (resumable)")
    gen.add_argument("--out", type=Path, required=True, help="dataset directory")
    for name, flag in OPTIONS.items():
        config_option(gen, DatasetConfig, name, flag)
    band = field_default(DatasetConfig, "band")
    gen.add_argument(
        "--band", help=f"J_o band 'low,high' counted as intermediate (default {band[0]},{band[1]})"
    )
    gen.add_argument("--maps", nargs="+", type=Path, default=None, help="map files to crop")
    config_option(gen, PotentialConfig, "resolution")
    config_option(gen, PotentialConfig, "window_size")
    config_option(gen, PotentialConfig, "footprint_raster")
    gen.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    gen.add_argument("--resume", action="store_true", help="continue an interrupted dataset")
    add_ray(gen, "shard")
    add_json(gen)
    gen.set_defaults(run=_run_dataset_generate)
    ins = ds.add_parser("inspect", help="summarise a dataset and verify its checksums")
    ins.add_argument("folder", type=Path)
    add_json(ins)
    ins.set_defaults(run=_run_dataset_inspect)


def _dataset_config(args):
    from npfield_wb.learning.dataset import DatasetConfig
    from npfield_wb.learning.generation import MANIFEST, read_manifest
    from npfield_wb.potential.config import PotentialConfig

    if args.resume and (args.out / MANIFEST).exists():
        config = DatasetConfig.from_dict(read_manifest(args.out)["config"])
    else:
        config = DatasetConfig()
    changes = config_changes(args, DatasetConfig)
    if args.band is not None:
        band = floats(args.band, "--band")
        if len(band) != 2:
            raise NPFieldError("--band must be two numbers 'low,high'")
        changes["band"] = tuple(band)
    if args.maps is not None:
        for path in args.maps:
            if not path.is_file():
                raise NPFieldError(f"{path}: no such map file")
        changes["map_files"] = tuple(str(p.resolve()) for p in args.maps)
    potential = config_changes(args, PotentialConfig)
    if potential:
        # A new resolution takes `s` with it (s defaults to the resolution).
        base = {**config.potential.to_dict(), **({"s": None} if "resolution" in potential else {})}
        changes["potential"] = PotentialConfig(**{**base, **potential})
    return dataclasses.replace(config, **changes) if changes else config


def _run_dataset_generate(args) -> None:
    from tqdm import tqdm

    from npfield_wb.learning.generation import default_workers, generate_dataset

    config = _dataset_config(args)
    workers = args.workers if args.workers is not None else default_workers()
    if workers <= 0:
        raise NPFieldError("--workers must be positive")
    if args.ray is not None and args.workers is not None:
        raise NPFieldError("--workers and --ray exclude each other (Ray places the shards)")
    with tqdm(
        total=config.shards, desc="shards", unit="shard", file=sys.stderr, disable=None
    ) as bar:
        manifest = generate_dataset(
            config, args.out, workers, args.resume, progress=bar.update, ray=args.ray
        )
    samples = sum(e["samples"] for e in manifest["shards"].values())
    result = {"folder": str(args.out), "shards": len(manifest["shards"]), "samples": samples}
    emit(result, args.json, f"{samples} samples in {len(manifest['shards'])} shards at {args.out}")


def _run_dataset_inspect(args) -> None:
    from npfield_wb.learning.generation import inspect_dataset

    report = inspect_dataset(args.folder)
    checks = "ok"
    if not report["checksums_ok"]:
        missing, corrupt = report["missing_shards"], report["corrupt_shards"]
        checks = "FAILED: " + "; ".join(
            f"{what} shards {', '.join(str(i) for i in shards)}"
            for what, shards in (("missing", missing), ("corrupt", corrupt))
            if shards
        )
        checks += " (dataset generate --resume makes them again)"
    emit(
        report,
        args.json,
        f"{report['samples']} samples, {report['maps']} maps, {report['arm_configs']} arm "
        f"configurations; checksums {checks}",
    )
    if not report["checksums_ok"]:
        raise SystemExit(1)  # like `sha256sum --check`: the data is bad, the command was not
