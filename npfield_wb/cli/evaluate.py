"""`npfield-wb eval`: the model on unseen maps and arm configurations."""

from __future__ import annotations

import sys
from pathlib import Path

from npfield_wb.cli.common import (
    add_json,
    config_from_args,
    config_option,
    emit,
    load_map_arg,
    write_result,
)

NAME = "eval"
HELP = "evaluate a model on unseen maps and arm configurations"


def add(sub) -> None:
    from npfield_wb.learning.evaluation import EvalConfig

    p = sub.add_parser(NAME, help=HELP)
    p.add_argument("--model", type=Path, help="checkpoint (default: the shipped model)")
    p.add_argument("--maps", nargs="+", type=Path, help="map files (default: 4 fresh generated)")
    p.add_argument("--resolution", type=float, help="m per cell for .map/.npy files (0.1)")
    config_option(p, EvalConfig, "arm_seed")
    config_option(p, EvalConfig, "unseen_arms")
    config_option(p, EvalConfig, "poses_per_arm", "--poses")
    p.add_argument("--out", type=Path, help="also write the JSON to this file")
    add_json(p)
    p.set_defaults(run=_run_eval)


def _run_eval(args) -> None:
    from tqdm import tqdm

    from npfield_wb.footprint import WholeBodyRobot
    from npfield_wb.learning.evaluation import EvalConfig, default_eval_maps, evaluate
    from npfield_wb.potential.npfield import NPField

    config = config_from_args(args, EvalConfig)
    npfield = NPField(args.model)
    if args.maps:
        grids = [load_map_arg(path, args.resolution) for path in args.maps]
    else:
        grids = default_eval_maps(resolution=npfield.resolution)
    robot = WholeBodyRobot()
    total = len(grids) * (3 + config.unseen_arms)
    with tqdm(total=total, desc="map x arm", file=sys.stderr, disable=None) as bar:
        report = evaluate(npfield, robot, grids, config, progress=bar.update)
    write_result(report, args.out)
    emit(report, args.json, "; ".join(_summary(k, report[f"{k}_arms"]) for k in ("seen", "unseen")))


def _summary(which: str, m: dict) -> str:
    arm_only = m["arm_only_recall"]
    arm_only = "-" if arm_only is None else f"{arm_only:.3f}"
    return (
        f"{which} arms: F1 {m['collision_f1']:.3f}, false alarms {m['false_alarm_rate']:.3f}, "
        f"grad cos {m['grad_cosine']:.3f}, RMSE {m['rmse']:.2f}, "
        f"arm-only recall {arm_only} of {m['arm_only_contacts']}"
    )
