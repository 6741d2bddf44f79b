"""`npfield-wb`: a thin shell over the library. Parse, call the API, print JSON or one line.

One module per command group; each has `NAME`, `HELP` and `add(subparsers)`, which registers its
commands and their `run(args)` functions. Options take their defaults from the config
dataclasses, so a group's `add` imports the layer it drives: only the group on the command line
is built in full (a user's `npfield-wb footprint` does not import torch or the benchmarks).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from npfield_wb.cli import (
    bench,
    dataset,
    demo,
    evaluate,
    export,
    footprint,
    maps,
    plan,
    query,
    train,
    view,
)
from npfield_wb.cli.common import (
    OUTPUT_OPTIONS,
    PROG,
    Parser,
    UsageError,
    check_output,
    file_problem,
    one_line,
)
from npfield_wb.errors import NPFieldError

COMMAND_GROUPS = (footprint, maps, query, dataset, train, evaluate, export, plan, demo, view, bench)


def build_parser(argv: list[str] | None = None) -> argparse.ArgumentParser:
    """The parser; with `argv`, only the command group it names is built in full."""
    parser = Parser(prog=PROG, description="Neural Potential Field planning for a Husky+UR5.")
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    named = None
    if argv is not None:
        names = {group.NAME for group in COMMAND_GROUPS}
        named = next((a for a in argv if not a.startswith("-")), None)
        named = named if named in names else None
    for group in COMMAND_GROUPS:
        if argv is None or group.NAME == named:
            group.add(sub)
        else:
            sub.add_parser(group.NAME, help=group.HELP)
    return parser


def _version() -> str:
    from npfield_wb import __version__

    return f"{PROG} {__version__}"


def main(argv: list[str] | None = None) -> int:
    """Run the CLI; returns the exit status (0 ok, 2 user error, 130 interrupted)."""
    try:
        argv = sys.argv[1:] if argv is None else list(argv)
        args = build_parser(argv).parse_args(argv)
        for name in OUTPUT_OPTIONS:
            if isinstance(getattr(args, name, None), Path):
                check_output(getattr(args, name))
        args.run(args)
    except UsageError as exc:
        print(one_line(exc), file=sys.stderr)
        return 2
    except NPFieldError as exc:
        print(f"{PROG}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    except OSError as exc:  # a file the user named cannot be read or written
        print(f"{PROG}: error: {file_problem(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted", file=sys.stderr)
        return 130
    return 0
