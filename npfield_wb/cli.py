"""`npfield-wb`: a thin shell over the library. Parse, call the API, print JSON or one line."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from npfield_wb.errors import NPFieldError

PROG = "npfield-wb"


class UsageError(NPFieldError):
    """A command line that does not parse."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise UsageError(f"{self.prog}: error: {message} (see --help)")


def _floats(text: str, what: str) -> np.ndarray:
    try:
        return np.array([float(v) for v in text.replace(" ", "").split(",") if v != ""])
    except ValueError:
        raise NPFieldError(f"{what} must be comma-separated numbers, got '{text}'") from None


def _emit(result: dict, as_json: bool, human: str) -> None:
    print(json.dumps(result) if as_json else human)


# ----------------------------------------------------------------------------------- footprint
def _add_footprint(sub) -> None:
    p = sub.add_parser("footprint", help="footprint of the robot for an arm configuration")
    group = p.add_mutually_exclusive_group()
    group.add_argument(
        "--pose", default="folded", help="folded | outstretched | side | random (default folded)"
    )
    group.add_argument("--q", help="six joint angles in radians, 'q1,...,q6' (write --q=-1,...)")
    p.add_argument("--seed", type=int, default=0, help="seed for --pose random")
    p.add_argument("--resolution", type=float, default=0.10, help="m per image cell (0.10)")
    p.add_argument("--size", type=int, default=50, help="image cells per side (50)")
    p.add_argument("--max-height", type=float, default=None, help="ignore geometry above (m)")
    p.add_argument("--png", type=Path, help="write a picture of the footprint")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_footprint)


def _run_footprint(args) -> None:
    from npfield_wb.footprint import (
        ARM_PRESETS,
        WholeBodyRobot,
        preset,
        sample_arm_configurations,
    )

    if args.resolution <= 0 or args.size <= 0:
        raise NPFieldError("--resolution and --size must be positive")
    robot = WholeBodyRobot()
    if args.q is not None:
        q = robot.validate_q(_floats(args.q, "--q"))
        pose = "custom"
    elif args.pose == "random":
        q = sample_arm_configurations(robot, 1, args.seed)[0]
        pose = "random"
    elif args.pose in ARM_PRESETS:
        q, pose = preset(args.pose), args.pose
    else:
        known = ", ".join([*sorted(ARM_PRESETS), "random"])
        raise NPFieldError(f"unknown arm pose '{args.pose}' (known: {known})")
    footprint = robot.footprint(q, max_height=args.max_height)
    image = footprint.image(args.resolution, args.size)
    result = {
        "pose": pose,
        "q": q.tolist(),
        "area_m2": footprint.area_m2,
        "bbox_m": footprint.bbox.tolist(),
        "reach_beyond_chassis_m": footprint.reach_beyond_chassis,
        "max_height_m": args.max_height,
        "resolution_m": args.resolution,
        "size": args.size,
        "polygon": footprint.rings(),
        "cells": np.argwhere(image).tolist(),
    }
    if args.png:
        from npfield_wb.viz.figures import plot_footprint

        result["png"] = str(plot_footprint(footprint, args.png, args.resolution, args.size))
    bbox = ", ".join(f"{v:.3f}" for v in footprint.bbox)
    _emit(
        result,
        args.json,
        f"{pose}: area {footprint.area_m2:.3f} m2, bbox [{bbox}] m, {int(image.sum())} cells",
    )


# ----------------------------------------------------------------------------------------- map
def _add_map(sub) -> None:
    p = sub.add_parser("map", help="inspect map files")
    maps = p.add_subparsers(dest="map_command", required=True, parser_class=_Parser)
    info = maps.add_parser("info", help="size, resolution and cell counts of a map file")
    info.add_argument("file", type=Path, help=".map (MovingAI), .yaml (map_server), .npy/.npz")
    info.add_argument("--resolution", type=float, help="m per cell for .map/.npy (default 0.1)")
    info.add_argument(
        "--unknown-free", action="store_true", help="treat unknown cells as free, not blocked"
    )
    info.add_argument("--json", action="store_true", help="print one JSON object")
    info.set_defaults(run=_run_map_info)


def _load_map_arg(path: Path, resolution: float | None, unknown_free: bool = False):
    from npfield_wb.maps import load_map

    if resolution is not None and not resolution > 0:
        raise NPFieldError("--resolution must be positive")
    return load_map(path, resolution, unknown_is_obstacle=not unknown_free)


def _run_map_info(args) -> None:
    grid = _load_map_arg(args.file, args.resolution, args.unknown_free)
    counts = grid.counts()
    result = {
        "file": str(args.file),
        "width": grid.width,
        "height": grid.height,
        "resolution": grid.resolution,
        "origin": list(grid.origin),
        **counts,
        "blocked": int(grid.blocked.sum()),
        "extent_m": list(grid.extent),
    }
    _emit(
        result,
        args.json,
        f"{args.file}: {grid.width} x {grid.height} cells at {grid.resolution} m, "
        f"{counts['occupied']} occupied, {counts['free']} free, {counts['unknown']} unknown",
    )


# --------------------------------------------------------------------------------------- query
def _add_query(sub) -> None:
    p = sub.add_parser("query", help="clearance of whole-body poses on a map")
    p.add_argument("--map", type=Path, required=True, help="map file")
    p.add_argument("--resolution", type=float, help="m per cell for .map/.npy (default 0.1)")
    p.add_argument("--poses", type=Path, required=True, help="CSV: x,y,theta,q1,...,q6")
    p.add_argument("--potential", choices=("exact", "grid"), default="exact")
    p.add_argument("--w1", type=float, default=15.0)
    p.add_argument("--w2", type=float, default=10.0)
    p.add_argument("--s", type=float, default=None, help="m per SDF unit (default: resolution)")
    p.add_argument("--out", type=Path, help="write the poses with their clearance as CSV")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_query)


def _run_query(args) -> None:
    from npfield_wb.potential.config import PotentialConfig
    from npfield_wb.potential.query import query_poses, read_pose_table, write_query_csv

    grid = _load_map_arg(args.map, args.resolution)
    table = read_pose_table(args.poses)
    config = PotentialConfig(w1=args.w1, w2=args.w2, s=args.s, resolution=grid.resolution)
    result = query_poses(grid, table, args.potential, config)
    if args.out:
        result["out"] = str(write_query_csv(args.out, table, result))
    d = np.asarray(result["distance_m"])
    _emit(
        result,
        args.json,
        f"{len(d)} poses ({args.potential}): min distance {d.min():.3f} m, "
        f"{int((d <= 0).sum())} in collision",
    )


# ------------------------------------------------------------------------------------- dataset
_DATASET_FLAGS = {
    # flag: (DatasetConfig field, type, help)
    "--shards": ("shards", int, "number of shards (8)"),
    "--maps-per-shard": ("maps_per_shard", int, "maps per shard (2)"),
    "--windows-per-map": ("windows_per_map", int, "local windows per map (8)"),
    "--arms-per-shard": ("arms_per_shard", int, "arm configurations per shard (8)"),
    "--arms-per-window": ("arms_per_window", int, "arm configurations per window (4)"),
    "--poses-per-arm": ("poses_per_arm", int, "base poses per window and arm (64)"),
    "--seed": ("seed", int, "master seed (0)"),
    "--label": ("label", str, "exact | grid (exact)"),
    "--band-fraction": ("band_fraction", float, "share of poses in the band (0.8)"),
    "--map-size": ("map_size_m", float, "side of generated maps, m (20)"),
}


def _add_dataset(sub) -> None:
    p = sub.add_parser("dataset", help="generate and inspect NPField datasets")
    ds = p.add_subparsers(dest="dataset_command", required=True, parser_class=_Parser)
    gen = ds.add_parser("generate", help="generate a sharded dataset (resumable)")
    gen.add_argument("--out", type=Path, required=True, help="dataset directory")
    for flag, (_, kind, text) in _DATASET_FLAGS.items():
        gen.add_argument(flag, type=kind, default=None, help=text)
    gen.add_argument("--band", help="J_o band 'low,high' counted as intermediate (1,46)")
    gen.add_argument("--map-kinds", help="generated kinds, comma-separated (city,corridors)")
    gen.add_argument("--maps", nargs="+", type=Path, default=None, help="map files to crop")
    gen.add_argument("--resolution", type=float, default=None, help="m per cell (0.1)")
    gen.add_argument("--window-size", type=int, default=None, help="window cells per side (50)")
    gen.add_argument("--workers", type=int, default=None, help="processes (default: cores)")
    gen.add_argument("--resume", action="store_true", help="continue an interrupted dataset")
    gen.add_argument("--json", action="store_true", help="print one JSON object")
    gen.set_defaults(run=_run_dataset_generate)
    ins = ds.add_parser("inspect", help="summarise a dataset and verify its checksums")
    ins.add_argument("folder", type=Path)
    ins.add_argument("--json", action="store_true", help="print one JSON object")
    ins.set_defaults(run=_run_dataset_inspect)


def _dataset_config(args):
    from dataclasses import replace

    from npfield_wb.potential.config import PotentialConfig
    from npfield_wb.potential.dataset import MANIFEST, DatasetConfig, read_manifest

    if args.resume and (args.out / MANIFEST).exists():
        config = DatasetConfig.from_dict(read_manifest(args.out)["config"])
    else:
        config = DatasetConfig()
    changes = {
        name: getattr(args, flag[2:].replace("-", "_"))
        for flag, (name, _, _) in _DATASET_FLAGS.items()
        if getattr(args, flag[2:].replace("-", "_")) is not None
    }
    if args.band is not None:
        band = _floats(args.band, "--band")
        if len(band) != 2:
            raise NPFieldError("--band must be two numbers 'low,high'")
        changes["band"] = tuple(band)
    if args.map_kinds is not None:
        changes["map_kinds"] = tuple(k for k in args.map_kinds.split(",") if k)
    if args.maps is not None:
        for path in args.maps:
            if not path.is_file():
                raise NPFieldError(f"{path}: no such map file")
        changes["map_files"] = tuple(str(p.resolve()) for p in args.maps)
    potential = {}
    if args.resolution is not None:
        potential["resolution"] = args.resolution
        potential["s"] = None
    if args.window_size is not None:
        potential["window_size"] = args.window_size
    if potential:
        base = config.potential.to_dict()
        if "resolution" in potential:
            base["s"] = None
        changes["potential"] = PotentialConfig(**{**base, **potential})
    return replace(config, **changes) if changes else config


def _run_dataset_generate(args) -> None:
    from tqdm import tqdm

    from npfield_wb.potential.dataset import default_workers, generate_dataset

    config = _dataset_config(args)
    workers = args.workers if args.workers is not None else default_workers()
    if workers <= 0:
        raise NPFieldError("--workers must be positive")
    with tqdm(
        total=config.shards, desc="shards", unit="shard", file=sys.stderr, disable=None
    ) as bar:
        manifest = generate_dataset(config, args.out, workers, args.resume, progress=bar.update)
    samples = sum(e["samples"] for e in manifest["shards"].values())
    result = {"folder": str(args.out), "shards": len(manifest["shards"]), "samples": samples}
    _emit(result, args.json, f"{samples} samples in {len(manifest['shards'])} shards at {args.out}")


def _run_dataset_inspect(args) -> None:
    from npfield_wb.potential.dataset import inspect_dataset

    report = inspect_dataset(args.folder)
    _emit(
        report,
        args.json,
        f"{report['samples']} samples, {report['maps']} maps, {report['arm_configs']} arm "
        f"configurations; checksums {'ok' if report['checksums_ok'] else 'FAILED'}",
    )
    if not report["checksums_ok"]:
        raise SystemExit(1)


# ---------------------------------------------------------------------------------------- demo
def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="run the embedded demo and write its pictures")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_demo)


def _run_demo(args) -> None:
    from npfield_wb.demo import run_demo

    summary = run_demo(args.out)
    _emit(summary, args.json, f"demo pictures written to {summary['out']}")


# --------------------------------------------------------------------------------------- bench
def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="measure performance; writes JSON")
    bench = p.add_subparsers(dest="bench", required=True, parser_class=_Parser)
    f = bench.add_parser("footprint", help="footprint polygon + image for new arm configurations")
    f.add_argument("--samples", type=int, default=500)
    f.add_argument("--seed", type=int, default=0)
    f.add_argument("--resolution", type=float, default=0.10)
    f.add_argument("--size", type=int, default=50)
    f.add_argument("--out", type=Path, help="also write the JSON to this file")
    f.add_argument("--json", action="store_true", help="print one JSON object")
    f.set_defaults(run=_run_bench_footprint)
    lab = bench.add_parser("labels", help="grid and exact labels per second, and their agreement")
    lab.add_argument("--poses-per-arm", type=int, default=2000)
    lab.add_argument("--seed", type=int, default=0)
    lab.add_argument("--workers", type=int, default=2, help="processes for the dataset figure")
    lab.add_argument("--out", type=Path, help="also write the JSON to this file")
    lab.add_argument("--json", action="store_true", help="print one JSON object")
    lab.set_defaults(run=_run_bench_labels)


def _run_bench_footprint(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.footprint_timing import bench_footprint
    from npfield_wb.footprint import WholeBodyRobot

    if args.samples <= 0:
        raise NPFieldError("--samples must be positive")
    robot = WholeBodyRobot()
    with tqdm(total=args.samples, desc="footprints", file=sys.stderr, disable=None) as bar:
        result = bench_footprint(
            robot, args.samples, args.seed, args.resolution, args.size, progress=bar.update
        )
    _write_result(result, args.out)
    _emit(
        result,
        args.json,
        f"footprint + image: median {result['footprint_ms_median']:.3f} ms, "
        f"p95 {result['footprint_ms_p95']:.3f} ms over {args.samples} configurations",
    )


def _run_bench_labels(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.label_timing import bench_labels
    from npfield_wb.footprint import WholeBodyRobot

    if args.poses_per_arm <= 0 or args.workers <= 0:
        raise NPFieldError("--poses-per-arm and --workers must be positive")
    robot = WholeBodyRobot()
    with tqdm(total=12, desc="map x arm", file=sys.stderr, disable=None) as bar:
        result = bench_labels(robot, args.poses_per_arm, 3, args.seed, args.workers, bar.update)
    _write_result(result, args.out)
    _emit(
        result,
        args.json,
        f"grid {result['grid_labels_per_s']:.0f}/s, exact {result['exact_labels_per_s']:.0f}/s, "
        f"agreement {result['agreement_separated']:.4f}, "
        f"dataset {result['dataset_samples_per_s']:.0f} samples/s",
    )


def _write_result(result: dict, path: Path | None) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2) + "\n")


# ---------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Neural Potential Field planning for a Husky+UR5.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_add_footprint, _add_map, _add_query, _add_dataset, _add_demo, _add_bench):
        add(sub)
    return parser


def _version() -> str:
    from npfield_wb import __version__

    return f"{PROG} {__version__}"


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 2 user error, 130 interrupted)."""
    try:
        args = build_parser().parse_args(argv)
        args.run(args)
    except UsageError as exc:
        print(_one_line(exc), file=sys.stderr)
        return 2
    except NPFieldError as exc:
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the user named cannot be read or written
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 0


def _one_line(exc: Exception) -> str:
    return " ".join(str(exc).split())


if __name__ == "__main__":
    sys.exit(main())
