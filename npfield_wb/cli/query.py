"""`npfield-wb query`: clearance of whole-body poses on a map (exact, grid or the model)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from npfield_wb.cli.common import (
    add_json,
    config_changes,
    config_from_args,
    config_option,
    emit,
    load_map_arg,
)
from npfield_wb.errors import NPFieldError

NAME = "query"
HELP = "clearance of whole-body poses on a map"


def add(sub) -> None:
    from npfield_wb.potential.config import PotentialConfig

    p = sub.add_parser(NAME, help=HELP)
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
    for name in ("w1", "w2", "s"):
        config_option(p, PotentialConfig, name)
    p.add_argument("--out", type=Path, help="write the poses with their clearance as CSV")
    add_json(p)
    p.set_defaults(run=_run_query)


def _run_query(args) -> None:
    from npfield_wb.potential.config import PotentialConfig
    from npfield_wb.potential.query import query_poses, read_pose_table, write_query_csv

    if args.potential is not None and args.model is not None:
        raise NPFieldError("give either --potential or --model, not both")
    if args.potential is None and config_changes(args, PotentialConfig):
        raise NPFieldError(
            "--w1, --w2 and --s go with --potential: the model answers with the settings it "
            "was trained with"
        )
    if args.out is not None and args.out.resolve() == args.poses.resolve():
        raise NPFieldError(f"--out {args.out} is the pose file itself; give another file")
    grid = load_map_arg(args.map, args.resolution)
    table = read_pose_table(args.poses)
    if args.potential is None:
        from npfield_wb.potential.query import query_model

        result = query_model(grid, table, args.model)
        if args.out:
            result["out"] = str(write_query_csv(args.out, table, result))
        j = np.asarray(result["potential"])
        threshold = result["config"]["w1"] * np.pi / 2
        emit(
            result,
            args.json,
            f"{len(j)} poses (model): {int((j > threshold).sum())} flagged unsafe",
        )
        return
    config = config_from_args(args, PotentialConfig, resolution=grid.resolution)
    result = query_poses(grid, table, args.potential, config)
    if args.out:
        result["out"] = str(write_query_csv(args.out, table, result))
    d = np.asarray(result["distance_m"])
    emit(
        result,
        args.json,
        f"{len(d)} poses ({args.potential}): min distance {d.min():.3f} m, "
        f"{int((d <= 0).sum())} in collision",
    )
