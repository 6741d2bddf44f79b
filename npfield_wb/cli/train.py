"""`npfield-wb train`: train the NPField network on a dataset (resumable)."""

from __future__ import annotations

import sys
from pathlib import Path

from npfield_wb.cli.common import add_json, config_from_args, config_option, emit
from npfield_wb.errors import NPFieldError

NAME = "train"
HELP = "train the NPField network on a dataset (resumable)"
OPTIONS = {
    "epochs": None,
    "groups_per_batch": None,
    "learning_rate": "--lr",
    "gradient_weight": None,
    "reconstruction_weight": None,
    "seed": None,
    "threads": None,
    "device": None,
    "augment": "--no-augment",
}


def add(sub) -> None:
    from npfield_wb.learning.train_config import TrainConfig

    p = sub.add_parser(NAME, help=HELP)
    p.add_argument("--dataset", type=Path, required=True, help="dataset directory")
    p.add_argument("--out", type=Path, required=True, help="checkpoint directory")
    for name, flag in OPTIONS.items():
        config_option(p, TrainConfig, name, flag)
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    add_json(p)
    p.set_defaults(run=_run_train)


def _run_train(args) -> None:
    from tqdm import tqdm

    from npfield_wb.learning.train_config import TrainConfig
    from npfield_wb.learning.training import train

    config = config_from_args(args, TrainConfig, base=_resumed_config(args))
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
    emit(
        summary, args.json, f"trained {len(result['history'])} epochs; best model {result['best']}"
    )


def _resumed_config(args):
    """With `--resume` and a run in `--out`, the settings it was trained with: a resumed run
    keeps them, and the command line need not repeat them. None otherwise."""
    from npfield_wb.learning.train_config import TrainConfig
    from npfield_wb.potential.checkpoint import read_checkpoint

    last = args.out / "last.pt"
    if not (args.resume and last.exists()):
        return None
    saved = read_checkpoint(last).get("train_config")
    if not isinstance(saved, dict):
        raise NPFieldError(f"{last}: holds no training settings to resume with")
    try:
        return TrainConfig.from_dict(saved)
    except (TypeError, ValueError, KeyError) as exc:
        raise NPFieldError(f"{last}: its training settings do not read ({exc})") from None
