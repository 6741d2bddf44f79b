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
    return (
        f"{which} arms: F1 {_figure(m['collision_f1'])}, false alarms "
        f"{_figure(m['false_alarm_rate'])}, grad cos {_figure(m['grad_cosine'])}, RMSE "
        f"{_figure(m['rmse'], '.2f')}, arm-only recall {_figure(m['arm_only_recall'])} of "
        f"{m['arm_only_contacts']}"
    )


def _figure(value: float | None, spec: str = ".3f") -> str:
    """A figure, or "-" where no sample measures it (no pose near an obstacle, no contact)."""
    return "-" if value is None else format(value, spec)
