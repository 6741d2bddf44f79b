"""Reading the JSON files of the project's directories (datasets, runs) with clear errors."""

from __future__ import annotations

import json
from pathlib import Path

from npfield_wb.errors import InputError


def read_json(folder: str | Path, name: str, kind: str) -> dict:
    """`folder/name` parsed, a JSON object; a missing file says `folder` is not a `kind`
    directory."""
    path = Path(folder) / name
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (FileNotFoundError, NotADirectoryError):
        raise InputError(f"{folder}: no {name} (not a {kind} directory)") from None
    except IsADirectoryError:
        raise InputError(f"{path} is a directory, not a {kind} directory's {name}") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not valid JSON (not UTF-8 text)") from None
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: not valid JSON ({exc.msg})") from None
    if not isinstance(data, dict):
        raise InputError(f"{path}: not a {kind} directory's {name} (not a JSON object)")
    return data
