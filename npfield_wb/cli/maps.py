"""`npfield-wb map info`: inspect map files."""

from __future__ import annotations

from pathlib import Path

from npfield_wb.cli.common import Parser, add_json, emit, load_map_arg

NAME = "map"
HELP = "inspect map files"


def add(sub) -> None:
    p = sub.add_parser(NAME, help=HELP)
    maps = p.add_subparsers(dest="map_command", required=True, parser_class=Parser)
    info = maps.add_parser("info", help="size, resolution and cell counts of a map file")
    info.add_argument("file", type=Path, help=".map (MovingAI), .yaml (map_server), .npy/.npz")
    info.add_argument("--resolution", type=float, help="m per cell for .map/.npy (default 0.1)")
    info.add_argument(
        "--unknown-free", action="store_true", help="treat unknown cells as free, not blocked"
    )
    add_json(info)
    info.set_defaults(run=_run_map_info)


def _run_map_info(args) -> None:
    grid = load_map_arg(args.file, args.resolution, args.unknown_free)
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
    emit(
        result,
        args.json,
        f"{args.file}: {grid.width} x {grid.height} cells at {grid.resolution} m, "
        f"{counts['occupied']} occupied, {counts['free']} free, {counts['unknown']} unknown",
    )
