"""The files a user hands in and the files the project writes: reading with one-line errors
that say what is wrong with the file, and writing atomically."""

from __future__ import annotations

import json
import os
from pathlib import Path

from npfield_wb.errors import InputError


def read_text(
    path: str | Path, kind: str, encoding: str = "utf-8", text: str = "a text file"
) -> str:
    """The text of `path`, a `kind` ("map file", "arm schedule").

    Raises:
        InputError: `{path}: no such {kind}`; `{path} is a directory, not a {kind}`;
            `{path}: not {text}` (not decodable as `encoding`).
    """
    path = Path(path)
    try:
        return path.read_text(encoding=encoding)
    except (FileNotFoundError, NotADirectoryError):
        raise InputError(f"{path}: no such {kind}") from None
    except IsADirectoryError:
        raise InputError(f"{path} is a directory, not a {kind}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not {text}") from None


def write_atomic(path: str | Path, data: bytes) -> None:
    """Write bytes to `path` so that readers see the old file or the whole new one."""
    path = Path(path)
    tmp = path.with_name(path.name + f".tmp{os.getpid()}")
    with open(tmp, "wb") as handle:
        handle.write(data)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)


def write_json_atomic(path: str | Path, obj) -> None:
    """`obj` as indented, key-sorted JSON, written atomically."""
    write_atomic(path, (json.dumps(obj, indent=2, sort_keys=True) + "\n").encode())
