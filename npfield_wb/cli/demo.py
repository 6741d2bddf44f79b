"""`npfield-wb demo`: the embedded demo and its pictures."""

from __future__ import annotations

from pathlib import Path

from npfield_wb.cli.common import add_json, emit

NAME = "demo"
HELP = "run the embedded demo and write its pictures"


def add(sub) -> None:
    p = sub.add_parser(NAME, help=HELP)
    p.add_argument("--out", type=Path, default=Path("out/demo"), help="output folder")
    add_json(p)
    p.set_defaults(run=_run_demo)


def _run_demo(args) -> None:
    from npfield_wb.demo import run_demo

    summary = run_demo(args.out)
    run = summary["run"]
    stow = summary["stow_to_pass"]
    planners = ", ".join(
        f"{name} {result['outcome']} (min clearance {result['min_clearance_m']:.3f} m)"
        for name, result in summary["global_planners"].items()
    )
    emit(
        summary,
        args.json,
        f"demo written to {summary['out']}: footprints, potential fields, and a run "
        f"({'reached the goal' if run['success'] else 'did not reach the goal'}, min clearance "
        f"{run['min_clearance_m']:.3f} m, median step {run['step_ms_median']:.1f} ms) with "
        f"{run['png']}, {run['clearance_png']} and the 3D page {run['html']}; through a "
        f"passage with the arm to the side, grid MPC on each global path: {planners}; "
        f"stowing to pass ({stow['outcome']}, {stow['reconfigurations']} reconfigurations, "
        f"min clearance {stow['min_clearance_m']:.3f} m): {stow['png']} and {stow['html']}",
    )
