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


def _write_result(result: dict, path: Path | None) -> None:
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2) + "\n")


# ---------------------------------------------------------------------------------------- main
def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog=PROG, description="Neural Potential Field planning for a Husky+UR5.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for add in (_add_footprint, _add_demo, _add_bench):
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
