"""What every command shares: the one-line parser, number lists, output, and options that take
their defaults and help texts from the config dataclasses (so a default lives in one place)."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
import json
import os
import re
import typing
from pathlib import Path

import numpy as np

from npfield_wb.errors import NPFieldError

PROG = "npfield-wb"


class UsageError(NPFieldError):
    """A command line that does not parse."""


class Parser(argparse.ArgumentParser):
    """An argument parser whose errors are one line (raised, for `main` to print), and that
    takes a value starting with a minus sign and a digit as a value, not an option (as
    Python 3.13's argparse does): `--start -2.5,1,0`, `--q -1.57,0,...`."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        # Python 3.11 and 3.12 take only a plain negative number (`-2.5`) as a value, so
        # every negative coordinate list needed `--start=-2.5,1,0`.
        self._negative_number_matcher = re.compile(r"-\.?\d")

    def error(self, message):
        raise UsageError(f"{self.prog}: error: {message} (see --help)")


def floats(text: str, what: str) -> np.ndarray:
    """`(K,) float64` from comma-separated numbers; `what` names the option in errors."""
    try:
        return np.array([float(v) for v in _items(text)])
    except ValueError:
        raise NPFieldError(f"{what} must be comma-separated numbers, got '{text}'") from None


def names(text: str, what: str) -> tuple[str, ...]:
    """Names from a comma-separated list; `what` names the option in errors."""
    try:
        return tuple(_items(text))
    except ValueError:
        raise NPFieldError(f"{what} must be comma-separated names, got '{text}'") from None


def _items(text: str) -> list[str]:
    """The comma-separated items of `text`, spaces removed; an empty one is refused, so that
    `1,,0` is not read as two numbers."""
    items = text.replace(" ", "").split(",")
    if "" in items:
        raise ValueError(f"an empty item in '{text}'")
    return items


def seed(text: str) -> int:
    """A seed option's value: a non-negative integer (what NumPy's generators take)."""
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"a seed is a non-negative integer, got '{text}'")
    return value


def emit(result: dict, as_json: bool, human: str) -> None:
    """Print the result as one JSON object, or the human line."""
    print(json.dumps(result) if as_json else human)


OUTPUT_OPTIONS = ("out", "png")
"""Options that name a file or folder a command writes; `check_output` checks them first."""


def check_output(path: Path) -> None:
    """Refuse an output path that cannot be written before any work is done: where a part of
    it is a file, or its nearest existing folder is not writable (a long run that fails only
    when it writes its result loses the run)."""
    existing = next(p for p in (path, *path.parents) if p.exists() or p == Path(p.anchor))
    if existing != path and not existing.is_dir():
        raise NPFieldError(f"{existing} is a file, so {path} cannot be made")
    if existing.is_dir() and not os.access(existing, os.W_OK):
        raise NPFieldError(f"{existing}: permission denied, so {path} cannot be written")
    if existing == path.parent:
        try:  # the one test some folders (/proc, a read-only mount) answer truly
            path.touch(exist_ok=False)
            path.unlink()
        except OSError as exc:
            raise NPFieldError(f"{path} cannot be written ({file_problem(exc)})") from None


def write_result(result: dict, path: Path | None) -> None:
    """Also write the JSON result to `path`, when given."""
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(result, indent=2) + "\n")


def load_map_arg(path: Path, resolution: float | None, unknown_free: bool = False):
    """The map file a command was given (`--map`, `--resolution`)."""
    from npfield_wb.maps import load_map

    if resolution is not None and not resolution > 0:
        raise NPFieldError("--resolution must be positive")
    return load_map(path, resolution, unknown_is_obstacle=not unknown_free)


def add_json(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def add_ray(parser: argparse.ArgumentParser, what: str) -> None:
    """`--ray [ADDRESS]`: run each of `what` as a Ray task (`npfield_wb.cluster`)."""
    parser.add_argument(
        "--ray",
        nargs="?",
        const="local",
        metavar="ADDRESS",
        help=f"make each {what} as a Ray task: alone, a local Ray with this machine's cores; "
        "'auto' or ray://host:port joins a cluster (needs npfield-wb[ray])",
    )


# ------------------------------------------------------------ options from config dataclasses
def field_help(cls, name: str) -> str:
    """The first sentence of field `name`'s entry in `cls`'s docstring `Attributes:` section."""
    doc = inspect.getdoc(cls) or ""
    match = re.search(rf"^(\s*){re.escape(name)}(?:, \w+)*: (.*(?:\n\1\s+.*)*)", doc, re.M)
    if match is None:
        raise NPFieldError(f"{cls.__name__}.{name} has no entry in its docstring")
    text = " ".join(match.group(2).split())
    first = re.split(r"(?<=[a-z0-9)])\. ", text, maxsplit=1)[0]
    return first.rstrip(".")


def field_default(cls, name: str):
    """The default of field `name` of dataclass `cls`."""
    for f in dataclasses.fields(cls):
        if f.name == name:
            if f.default is not dataclasses.MISSING:
                return f.default
            if f.default_factory is not dataclasses.MISSING:
                return f.default_factory()
    raise NPFieldError(f"{cls.__name__} has no field '{name}' with a default")


def _dest(cls, name: str) -> str:
    return f"{cls.__name__}__{name}"


def _text(value) -> str:
    if isinstance(value, tuple):
        return ",".join(str(v) for v in value)
    return str(value)


def config_option(
    parser: argparse.ArgumentParser,
    cls,
    name: str,
    flag: str | None = None,
    kind=None,
    text: str | None = None,
) -> None:
    """An option for field `name` of config `cls`: its help is the field's docstring entry
    (or `text`) with the dataclass's default; unset, it leaves the default to the dataclass.

    A bool field that defaults to True becomes `--no-<flag>`; a tuple field takes a
    comma-separated list.
    """
    default = field_default(cls, name)
    flag = flag or "--" + name.replace("_", "-")
    help_text = (text or field_help(cls, name)).replace("%", "%%")
    dest = _dest(cls, name)
    if isinstance(default, bool):
        parser.add_argument(
            flag,
            dest=dest,
            action="store_const",
            const=not default,
            default=None,
            help=f"switch off (on by default): {help_text}" if default else help_text,
        )
        return
    if kind is None:
        kind = _tuple_of_strings if isinstance(default, tuple) else type(default)
        if default is None:
            kind = _optional_type(cls, name)
        if name.endswith("seed"):
            kind = seed
    metavar = flag.lstrip("-").replace("-", "_").upper()
    parser.add_argument(
        flag,
        dest=dest,
        type=kind,
        default=None,
        metavar=metavar,
        help=f"{help_text} (default {_text(default)})",
    )


def _optional_type(cls, name: str):
    """The type `X` of a field annotated `X | None` (`int | None` takes `--runs 3`, not 3.0)."""
    hint = typing.get_type_hints(cls)[name]
    kinds = [k for k in typing.get_args(hint) if k is not type(None)]
    if len(kinds) != 1 or kinds[0] not in (int, float, str):
        raise NPFieldError(f"{cls.__name__}.{name}: no command-line type for {hint}")
    return kinds[0]


def _tuple_of_strings(text: str) -> tuple[str, ...]:
    try:
        return tuple(_items(text))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated names, got '{text}' (an empty name)"
        ) from None


def config_changes(args: argparse.Namespace, cls) -> dict:
    """The fields of `cls` the command line set, as `{name: value}`."""
    prefix = f"{cls.__name__}__"
    return {
        key[len(prefix) :]: value
        for key, value in vars(args).items()
        if key.startswith(prefix) and value is not None
    }


def option_value(args: argparse.Namespace, cls, name: str):
    """What the command line set for field `name` of `cls`, else the field's default."""
    value = getattr(args, _dest(cls, name))
    return field_default(cls, name) if value is None else value


def config_from_args(args: argparse.Namespace, cls, base=None, **fixed):
    """`base` (default `cls()`) with what the command line set, and `fixed`, replaced."""
    changes = {**config_changes(args, cls), **fixed}
    return dataclasses.replace(base, **changes) if base is not None else cls(**changes)


def parameter_option(
    parser: argparse.ArgumentParser, function, name: str, flag: str | None = None, text: str = ""
) -> None:
    """An option whose default is that of parameter `name` of `function` (one place)."""
    default = inspect.signature(function).parameters[name].default
    if default is inspect.Parameter.empty:
        raise NPFieldError(f"{function.__name__}({name}) has no default")
    kind = seed if name.endswith("seed") else type(default)
    if isinstance(default, tuple):
        kind = str
        default = ",".join(str(v) for v in default)
    flag = flag or "--" + name.replace("_", "-")
    parser.add_argument(flag, type=kind, default=default, help=f"{text} (default {default})")


def one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split())


def file_problem(exc: OSError) -> str:
    """What an operating-system error on a file the user named says, in words (not
    `[Errno 17] File exists: 'a.png'`)."""
    name = exc.filename
    if name is None:
        return one_line(exc)
    if isinstance(exc, FileExistsError):
        if Path(name).is_dir():
            return f"{name} exists already"
        return f"{name} is a file, so no folder can be made there for the output"
    if isinstance(exc, NotADirectoryError):
        return f"{name}: a part of this path is a file, not a folder"
    if isinstance(exc, IsADirectoryError):
        return f"{name} is a folder, not a file"
    if isinstance(exc, PermissionError):
        return f"{name}: permission denied"
    return f"{name}: {(exc.strerror or one_line(exc)).lower()}"
