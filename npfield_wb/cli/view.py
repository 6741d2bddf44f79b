"""`npfield-wb view`: a planned run in Meshcat, live or as an HTML page."""

from __future__ import annotations

import sys
from pathlib import Path

from npfield_wb.cli.common import add_json, emit

NAME = "view"
HELP = "show a planned run in Meshcat (live, or as an HTML file)"


def add(sub) -> None:
    p = sub.add_parser(NAME, help=HELP)
    p.add_argument("run_dir", type=Path, metavar="RUN", help="the --out folder of `plan`")
    p.add_argument("--html", type=Path, help="write a self-contained HTML page instead")
    add_json(p)
    p.set_defaults(run=_run_view)


def _run_view(args) -> None:
    import time

    from npfield_wb.footprint import WholeBodyRobot
    from npfield_wb.sim.run_files import read_run_meta
    from npfield_wb.viz.run_view import export_html, run_scene, start_visualizer, stop_visualizer

    read_run_meta(args.run_dir)  # a clear error before any server starts
    robot = WholeBodyRobot()
    if args.html is not None:
        page = export_html(args.run_dir, args.html, robot)
        size = page.stat().st_size
        emit(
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
        emit({"url": vis.url()}, args.json, f"Meshcat at {vis.url()} (Ctrl-C to stop)")
        sys.stdout.flush()
        while True:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    finally:
        stop_visualizer(vis)
