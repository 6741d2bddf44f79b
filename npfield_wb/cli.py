"""`npfield-wb`: a thin shell over the library. Parse, call the API, print JSON or one line."""

from __future__ import annotations

import argparse
import dataclasses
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
    p.add_argument(
        "--potential",
        choices=("exact", "grid"),
        default=None,
        help="exact (Coal) or grid labels; without it (or with --model) the NPField model answers",
    )
    p.add_argument("--model", type=Path, help="NPField checkpoint (default: the shipped model)")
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
    if args.potential is not None and args.model is not None:
        raise NPFieldError("give either --potential or --model, not both")
    if args.potential is None:
        from npfield_wb.potential.query import query_model

        result = query_model(grid, table, args.model)
        if args.out:
            result["out"] = str(write_query_csv(args.out, table, result))
        j = np.asarray(result["potential"])
        threshold = result["config"]["w1"] * np.pi / 2
        _emit(
            result,
            args.json,
            f"{len(j)} poses (model): {int((j > threshold).sum())} flagged unsafe",
        )
        return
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


# --------------------------------------------------------------------------------------- train
def _add_train(sub) -> None:
    p = sub.add_parser("train", help="train the NPField network on a dataset (resumable)")
    p.add_argument("--dataset", type=Path, required=True, help="dataset directory")
    p.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    p.add_argument("--epochs", type=int, default=20)
    p.add_argument("--groups-per-batch", type=int, default=32)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--gradient-weight", type=float, default=0.05)
    p.add_argument("--reconstruction-weight", type=float, default=0.1)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--device", default="cpu", help="cpu | cuda | auto")
    p.add_argument("--no-augment", action="store_true", help="no D4 turn/mirror augmentation")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_train)


def _run_train(args) -> None:
    from tqdm import tqdm

    from npfield_wb.potential.training import TrainConfig, train

    if args.epochs <= 0 or args.groups_per_batch <= 0 or args.lr <= 0 or args.threads <= 0:
        raise NPFieldError("--epochs, --groups-per-batch, --lr and --threads must be positive")
    config = TrainConfig(
        epochs=args.epochs,
        groups_per_batch=args.groups_per_batch,
        learning_rate=args.lr,
        gradient_weight=args.gradient_weight,
        reconstruction_weight=args.reconstruction_weight,
        seed=args.seed,
        threads=args.threads,
        device=args.device,
        augment=not args.no_augment,
    )
    bar = tqdm(desc="training", unit="step", file=sys.stderr, disable=None)

    def progress(done, total, running):
        bar.total = total
        bar.n = done
        bar.set_postfix(
            value=f"{running.get('value', 0):.4f}", grad=f"{running.get('gradient', 0):.3f}"
        )
        bar.refresh()

    with bar:
        result = train(args.dataset, args.out, config, args.resume, progress, log=bar.write)
    last = result["history"][-1] if result["history"] else {}
    summary = {
        "best": result["best"],
        "last": result["last"],
        "epochs": len(result["history"]),
        "final": last,
    }
    _emit(
        summary, args.json, f"trained {len(result['history'])} epochs; best model {result['best']}"
    )


# ---------------------------------------------------------------------------------------- eval
def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="evaluate a model on unseen maps and arm configurations")
    p.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    p.add_argument("--maps", nargs="+", type=Path, help="map files (default: 4 fresh generated)")
    p.add_argument("--resolution", type=float, help="m per cell for .map/.npy files (0.1)")
    p.add_argument("--arm-seed", type=int, default=2024, help="seed of the unseen arm poses")
    p.add_argument("--unseen-arms", type=int, default=4)
    p.add_argument("--poses", type=int, default=300, help="poses per map and arm configuration")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_eval)


def _run_eval(args) -> None:
    from tqdm import tqdm

    from npfield_wb.footprint import WholeBodyRobot
    from npfield_wb.potential.evaluation import EvalConfig, default_eval_maps, evaluate
    from npfield_wb.potential.npfield import NPField

    if args.poses <= 0 or args.unseen_arms <= 0:
        raise NPFieldError("--poses and --unseen-arms must be positive")
    npfield = NPField(args.model)
    if args.maps:
        grids = [_load_map_arg(path, args.resolution) for path in args.maps]
    else:
        grids = default_eval_maps(resolution=npfield.resolution)
    config = EvalConfig(
        poses_per_arm=args.poses, unseen_arms=args.unseen_arms, arm_seed=args.arm_seed
    )
    robot = WholeBodyRobot()
    total = len(grids) * (3 + args.unseen_arms)
    with tqdm(total=total, desc="map x arm", file=sys.stderr, disable=None) as bar:
        report = evaluate(npfield, robot, grids, config, progress=bar.update)
    _write_result(report, args.out)
    seen, unseen = report["seen_arms"], report["unseen_arms"]
    _emit(
        report,
        args.json,
        f"seen arms: F1 {seen['collision_f1']:.3f}, grad cos {seen['grad_cosine']:.3f}, "
        f"RMSE {seen['rmse']:.2f}; unseen arms: F1 {unseen['collision_f1']:.3f}, "
        f"grad cos {unseen['grad_cosine']:.3f}, RMSE {unseen['rmse']:.2f}",
    )


# ---------------------------------------------------------------------------------------- plan
def _add_plan(sub) -> None:
    p = sub.add_parser("plan", help="plan and simulate a run with the MPC")
    where = p.add_mutually_exclusive_group(required=True)
    where.add_argument("--map", type=Path, help="map file")
    where.add_argument("--generated", type=int, help="seed of a generated scenario")
    p.add_argument("--resolution", type=float, help="m per cell for .map/.npy (default 0.1)")
    p.add_argument("--start", help="x,y,theta (world frame); default: the scenario's")
    p.add_argument(
        "--goal",
        help="x,y,theta; default: the scenario's (a run ends within 0.1 m of x,y; theta is "
        "not tracked: the reference's heading follows the path)",
    )
    arm = p.add_mutually_exclusive_group()
    arm.add_argument("--arm", default="folded", help="folded | outstretched | side (folded)")
    arm.add_argument("--arm-schedule", type=Path, help="CSV t,q1,...,q6 (t in seconds from 0)")
    p.add_argument("--model", type=Path, help="NPField checkpoint (default: the shipped model)")
    p.add_argument(
        "--potential",
        choices=("npfield", "grid", "none"),
        default="npfield",
        help="obstacle term: the NPField model, the exact grid potential, or none",
    )
    p.add_argument("--vehicle", choices=("diff_drive", "bicycle"), default="diff_drive")
    p.add_argument(
        "--no-compile",
        action="store_true",
        help="run the solver's functions in CasADi's virtual machine (no C compiler needed)",
    )
    p.add_argument(
        "--no-safety-filter",
        action="store_true",
        help="send plans unchecked (no exact whole-body check of the next states)",
    )
    p.add_argument("--speed", type=float, default=0.6, help="reference speed, m/s")
    p.add_argument(
        "--time-limit",
        type=float,
        default=60.0,
        help="simulated seconds (raised to 3x the reference's travel time where that is longer)",
    )
    p.add_argument("--out", type=Path, default=Path("out/plan"), help="run directory")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_plan)


def _read_schedule(path: Path):
    from npfield_wb.mpc.closed_loop import ArmSchedule

    try:
        text = path.read_text()
    except FileNotFoundError:
        raise NPFieldError(f"{path}: no such arm schedule") from None
    except IsADirectoryError:
        raise NPFieldError(f"{path}: is a folder, not an arm schedule CSV") from None
    except UnicodeDecodeError:
        raise NPFieldError(f"{path}: not a text file (an arm schedule is a CSV)") from None
    rows = [line.split(",") for line in text.splitlines() if line.strip()]
    if not rows or [c.strip() for c in rows[0]] != ["t", "q1", "q2", "q3", "q4", "q5", "q6"]:
        raise NPFieldError(f"{path}: the header must be 't,q1,q2,q3,q4,q5,q6'")
    if len(rows) == 1:
        raise NPFieldError(f"{path}: no configuration after the header")
    for k, row in enumerate(rows[1:], start=1):
        if len(row) != 7:
            raise NPFieldError(f"{path}: row {k} after the header has {len(row)} values, not 7")
    try:
        data = np.array([[float(v) for v in row] for row in rows[1:]])
    except ValueError:
        raise NPFieldError(f"{path}: a value is not a number") from None
    return ArmSchedule(data[:, 0], data[:, 1:])


def _run_plan(args) -> None:
    from npfield_wb.footprint import ARM_PRESETS, WholeBodyRobot, preset
    from npfield_wb.mpc.closed_loop import ArmSchedule, LoopConfig, run_closed_loop
    from npfield_wb.mpc.controller import MPCConfig
    from npfield_wb.mpc.provider_factory import make_provider
    from npfield_wb.mpc.scenarios import generated_scenario
    from npfield_wb.viz.run_outputs import write_run_outputs

    robot = WholeBodyRobot()
    if args.generated is not None:
        scenario = generated_scenario(args.generated)
        grid, start, goal = scenario.grid, scenario.start, scenario.goal
        map_ref = {"generated": args.generated, "name": grid.name}
    else:
        grid = _load_map_arg(args.map, args.resolution)
        if args.start is None or args.goal is None:
            raise NPFieldError("--start and --goal are needed with --map")
        start = goal = None
        map_ref = {"file": str(args.map.resolve()), "resolution": grid.resolution}
    if args.start is not None:
        start = _floats(args.start, "--start")
    if args.goal is not None:
        goal = _floats(args.goal, "--goal")
    for name, value in (("--start", start), ("--goal", goal)):
        if len(value) != 3 or not np.all(np.isfinite(value)):
            raise NPFieldError(f"{name} must be three finite numbers x,y,theta")
    if args.arm_schedule is not None:
        schedule = _read_schedule(args.arm_schedule)
        for q in schedule.configurations:
            robot.validate_q(q)
    else:
        if args.arm not in ARM_PRESETS:
            raise NPFieldError(f"unknown arm pose '{args.arm}' (known: {', '.join(ARM_PRESETS)})")
        schedule = ArmSchedule.constant(preset(args.arm))
    if not all(np.isfinite(v) and v > 0 for v in (args.speed, args.time_limit)):
        raise NPFieldError("--speed and --time-limit must be positive numbers")
    mpc_config = MPCConfig(model=args.vehicle, compile=not args.no_compile)
    if args.speed > mpc_config.v_max:
        raise NPFieldError(
            f"--speed {args.speed} m/s exceeds the vehicle's top speed, {mpc_config.v_max} m/s"
        )
    if args.model is not None and args.potential != "npfield":
        raise NPFieldError("--model goes with --potential npfield")
    provider = make_provider(args.potential, robot, grid, schedule.configurations, args.model)
    loop = LoopConfig(speed=args.speed, time_limit_s=args.time_limit)
    if args.no_safety_filter:
        loop = dataclasses.replace(loop, safety_filter=None)
    run = run_closed_loop(grid, robot, provider, start, goal, schedule, mpc_config, loop)
    meta = {
        "map": map_ref,
        "start": list(map(float, start)),
        "goal": list(map(float, goal)),
        "potential": args.potential,
        "model": str(provider.npfield.path) if args.potential == "npfield" else None,
        "mpc": dataclasses.asdict(mpc_config),
        "loop": dataclasses.asdict(loop),
    }
    meta = json.loads(json.dumps(meta, default=list))
    title = f"{grid.name or 'map'}, {args.potential} potential, {args.arm_schedule or args.arm} arm"
    written = write_run_outputs(args.out, run, meta, robot, grid, title)
    result = {**run.metrics(), **written}
    clearance = result["min_clearance_m"]
    clearance = "n/a" if clearance is None else f"{clearance:.3f} m"
    if result["step_ms_median"] is None:
        # Start within the goal tolerance: the run ends before its first step.
        human = f"already at the goal, min clearance {clearance}"
    else:
        human = (
            f"{'reached the goal' if result['success'] else 'did not reach the goal'} in "
            f"{result['time_s']:.1f} s, min clearance {clearance}, "
            f"median step {result['step_ms_median']:.1f} ms"
        )
    _emit(result, args.json, f"{human}; run written to {args.out}")


# ---------------------------------------------------------------------------------------- demo
def _add_demo(sub) -> None:
    p = sub.add_parser("demo", help="run the embedded demo and write its pictures")
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_demo)


def _run_demo(args) -> None:
    from npfield_wb.demo import run_demo

    summary = run_demo(args.out)
    run = summary["run"]
    _emit(
        summary,
        args.json,
        f"demo written to {summary['out']}: footprints, potential fields, and a run "
        f"({'reached the goal' if run['success'] else 'did not reach the goal'}, min clearance "
        f"{run['min_clearance_m']:.3f} m, median step {run['step_ms_median']:.1f} ms) with "
        f"{run['png']}, {run['clearance_png']} and the 3D page {run['html']}",
    )


# ---------------------------------------------------------------------------------------- view
def _add_view(sub) -> None:
    p = sub.add_parser("view", help="show a planned run in Meshcat (live, or as an HTML file)")
    p.add_argument("run_dir", type=Path, metavar="RUN", help="the --out folder of `plan`")
    p.add_argument("--html", type=Path, help="write a self-contained HTML page instead")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(run=_run_view)


def _run_view(args) -> None:
    import time

    from npfield_wb.footprint import WholeBodyRobot
    from npfield_wb.mpc.run_io import read_run_meta
    from npfield_wb.viz.run_view import export_html, run_scene, start_visualizer, stop_visualizer

    read_run_meta(args.run_dir)  # a clear error before any server starts
    robot = WholeBodyRobot()
    if args.html is not None:
        page = export_html(args.run_dir, args.html, robot)
        size = page.stat().st_size
        _emit(
            {"html": str(page), "bytes": size},
            args.json,
            f"wrote {page} ({size / 1e6:.1f} MB); open it in a browser, no server needed",
        )
        return
    import signal

    # A terminate, like Ctrl-C, stops the Meshcat server too (it runs in its own session).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    vis = start_visualizer()
    try:
        run_scene(vis, args.run_dir, robot)
        _emit({"url": vis.url()}, args.json, f"Meshcat at {vis.url()} (Ctrl-C to stop)")
        sys.stdout.flush()
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        stop_visualizer(vis)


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
    tab = bench.add_parser("tables", help="grid MPC pose table + spline build, 10 cm and 2 cm")
    tab.add_argument("--resolutions", default="0.1,0.02", help="comma-separated, metres")
    tab.add_argument("--size", type=float, default=14.0, help="map side, metres (14)")
    tab.add_argument("--out", type=Path, help="also write the JSON to this file")
    tab.add_argument("--json", action="store_true", help="print one JSON object")
    tab.set_defaults(run=_run_bench_tables)
    mod = bench.add_parser("model", help="encoder and exported NPFunction timings")
    mod.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    mod.add_argument("--repeats", type=int, default=200)
    mod.add_argument("--no-compile", action="store_true", help="skip the compiled (C) timings")
    mod.add_argument("--out", type=Path, help="also write the JSON to this file")
    mod.add_argument("--json", action="store_true", help="print one JSON object")
    mod.set_defaults(run=_run_bench_model)
    mpc = bench.add_parser(
        "mpc", help="closed-loop MPC on generated scenarios: step timings and outcomes"
    )
    mpc.add_argument("--scenarios", type=int, default=20, help="generated scenarios (20)")
    mpc.add_argument("--first-seed", type=int, default=0, help="seed of the first scenario")
    mpc.add_argument("--arms", default="folded,outstretched,side", help="comma-separated presets")
    mpc.add_argument("--providers", default="npfield,grid", help="comma-separated potentials")
    mpc.add_argument("--no-mismatch", action="store_true", help="skip planned-folded runs")
    mpc.add_argument("--time-limit", type=float, default=40.0, help="simulated s per run")
    mpc.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    mpc.add_argument("--no-compile", action="store_true", help="NPField solver in the VM")
    mpc.add_argument("--max-iter", type=int, default=2, help="SQP iterations per step (2)")
    mpc.add_argument("--out", type=Path, default=Path("out/bench_mpc"), help="run folder")
    mpc.add_argument("--json", action="store_true", help="print one JSON object")
    mpc.set_defaults(run=_run_bench_mpc)
    plan = bench.add_parser(
        "planning", help="Theta* + MPC (NPField, grid) against OMPL's sampling planners"
    )
    plan.add_argument("--scenarios", type=int, default=20, help="generated problems (20)")
    plan.add_argument("--first-seed", type=int, default=0)
    plan.add_argument(
        "--maps",
        type=Path,
        help="folder of real maps to crop problems from (default: ../shared/maps if present)",
    )
    plan.add_argument("--crops-per-map", type=int, default=1)
    plan.add_argument("--sampling-time", type=float, default=2.0, help="s for RRT*, Informed")
    plan.add_argument(
        "--ablation",
        choices=("integral", "w2_1", "resolution", "unfiltered"),
        help="variants beside the rest: integral, w2_1 or resolution (grid MPC on 2 cm "
        "tables, beside the 10 cm one), all without the safety filter; unfiltered (both MPC "
        "stacks without the safety filter)",
    )
    plan.add_argument("--quick", action="store_true", help="a few problems, for CI (< 2 min)")
    plan.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    plan.add_argument("--no-compile", action="store_true", help="NPField solver in the VM")
    plan.add_argument("--out", type=Path, default=Path("out/bench_planning"), help="run folder")
    plan.add_argument("--json", action="store_true", help="print one JSON object")
    plan.set_defaults(run=_run_bench_planning)
    scene = bench.add_parser("scene", help="Meshcat scene build time for a large map")
    scene.add_argument("--size", type=float, default=50.0, help="map side, metres (50)")
    scene.add_argument("--out", type=Path, help="also write the JSON to this file")
    scene.add_argument("--json", action="store_true", help="print one JSON object")
    scene.set_defaults(run=_run_bench_scene)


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


def _run_bench_tables(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.table_timing import ARMS, bench_tables
    from npfield_wb.footprint import WholeBodyRobot

    resolutions = tuple(float(v) for v in _floats(args.resolutions, "--resolutions"))
    with tqdm(
        total=len(resolutions) * len(ARMS), desc="tables", file=sys.stderr, disable=None
    ) as bar:
        result = bench_tables(WholeBodyRobot(), resolutions, args.size, progress=bar.update)
    _write_result(result, args.out)
    _emit(
        result,
        args.json,
        "; ".join(
            f"{res} m: {r['cells'] / 1e6:.1f} M values, table {r['table_s']:.2f} s, "
            f"spline {r['spline_s']:.2f} s per arm"
            for res, r in result["by_resolution"].items()
        ),
    )


def _run_bench_model(args) -> None:
    from npfield_wb.bench.model_timing import bench_model
    from npfield_wb.potential.npfield import NPField

    if args.repeats <= 0:
        raise NPFieldError("--repeats must be positive")
    result = bench_model(NPField(args.model), args.repeats, compiled=not args.no_compile)
    _write_result(result, args.out)
    _emit(
        result,
        args.json,
        f"encode {result['encode_ms']:.2f} ms, NPFunction {result['npfunction_us']:.1f} us, "
        f"with gradient {result['npfunction_grad_us']:.1f} us",
    )


def _run_bench_mpc(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.mpc_study import MPCStudyConfig, run_study

    config = MPCStudyConfig(
        scenarios=args.scenarios,
        first_seed=args.first_seed,
        arms=tuple(a for a in args.arms.split(",") if a),
        providers=tuple(p for p in args.providers.split(",") if p),
        mismatch=not args.no_mismatch,
        time_limit_s=args.time_limit,
        compile=not args.no_compile,
        max_iter=args.max_iter,
    )
    # Runs already in --out are kept: an interrupted study resumes.
    with tqdm(total=len(config.jobs()), desc="runs", file=sys.stderr, disable=None) as bar:
        result = run_study(config, args.out, args.model, bar.update)
    _write_result(result, args.out / "summary.json")
    lines = []
    for name, entry in result["providers"].items():
        lines.append(
            f"{name}: success {entry['success_rate']:.2f}, collisions {entry['collisions']}, "
            f"step median {entry['step_ms_median']:.1f} ms, p95 {entry['step_ms_p95']:.1f} ms"
        )
    _emit(result, args.json, "\n".join(lines))


def _real_maps(folder: Path | None) -> tuple[str, ...]:
    if folder is None:
        # The workspace's real maps sit beside the checkout; a user's machine has none.
        default = Path("..") / "shared" / "maps"
        folder = default if default.is_dir() else None
    if folder is None:
        return ()
    if not folder.is_dir():
        raise NPFieldError(f"{folder}: no such maps folder")
    files = sorted(folder.rglob("*.map")) + sorted(folder.rglob("*.yaml"))
    return tuple(str(f) for f in files)


def _run_bench_planning(args) -> None:
    from tqdm import tqdm

    from npfield_wb.bench.planning import PlanningBenchConfig, run_benchmark

    if args.quick:
        config = PlanningBenchConfig(
            scenarios=2,
            first_seed=args.first_seed,
            arm_cases=("folded", "schedule"),
            sampling_time_s=0.5,
            time_limit_s=30.0,
            ablation=args.ablation,
        )
    else:
        config = PlanningBenchConfig(
            scenarios=args.scenarios,
            first_seed=args.first_seed,
            maps=_real_maps(args.maps),
            crops_per_map=args.crops_per_map,
            sampling_time_s=args.sampling_time,
            ablation=args.ablation,
        )
    with tqdm(desc="planning runs", file=sys.stderr, disable=None) as bar:

        def progress(done: int, total: int | None = None) -> None:
            if total is not None:
                bar.total = total
            bar.update(done)

        result = run_benchmark(config, args.out, args.model, progress, not args.no_compile)
    _write_result(result, args.out / "summary.json")
    lines = [
        f"{name}: success {e['success_rate']:.2f}, collisions {e['collisions']}"
        for name, e in result["planners"].items()
    ]
    lines.append(f"table: {result['files']['table']}")
    _emit(result, args.json, "\n".join(lines))


def _run_bench_scene(args) -> None:
    from npfield_wb.bench.scene_timing import bench_scene
    from npfield_wb.footprint import WholeBodyRobot

    if not args.size > 0:
        raise NPFieldError("--size must be positive")
    result = bench_scene(WholeBodyRobot(), args.size)
    _write_result(result, args.out)
    _emit(
        result,
        args.json,
        f"{args.size:g} m map ({result['obstacle_boxes']} boxes): scene built in "
        f"{result['scene_build_s']:.2f} s, robot posed in {result['pose_update_s'] * 1e3:.0f} ms",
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
    for add in (
        _add_footprint,
        _add_map,
        _add_query,
        _add_dataset,
        _add_train,
        _add_eval,
        _add_plan,
        _add_demo,
        _add_view,
        _add_bench,
    ):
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
