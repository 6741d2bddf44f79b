"""Numeric CSV tables with a header: pose tables, arm schedules, run trajectories.

Every reader of a CSV the user hands in goes through `read_numeric_csv`, so a bad file gets the
same one-line errors everywhere: the file, the row (1 is the first row under the header) and
what is wrong with it.
"""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from npfield_wb.errors import InputError


def read_numeric_csv(
    path: str | Path,
    kind: str,
    columns: Sequence[str] | None = None,
    required: Sequence[str] = (),
    finite: bool = True,
) -> tuple[list[str], np.ndarray]:
    """Read a CSV of numbers under a header line.

    Args:
        path: the file.
        kind: what the file is, for messages ("pose file", "arm schedule").
        columns: the exact header, when the file has a fixed layout.
        required: columns the header must hold (for layouts that may grow).
        finite: refuse NaN and infinite values.

    Returns:
        `(header, data)`: the header's names and `(N, C) float64`; blank lines are skipped.

    Raises:
        InputError: no such file, a folder, not text, a wrong header, no rows, a row of the
            wrong length, or a value that is not a (finite) number.
    """
    path = Path(path)
    try:
        with path.open(newline="", encoding="utf-8-sig") as handle:  # a BOM is not text
            rows = list(csv.reader(handle))
    except FileNotFoundError:
        raise InputError(f"{path}: no such {kind}") from None
    except IsADirectoryError:
        raise InputError(f"{path}: is a folder; the {kind} must be a CSV file") from None
    except (UnicodeDecodeError, csv.Error):
        raise InputError(f"{path}: not a text file; the {kind} must be a CSV file") from None
    header = [c.strip() for c in rows[0]] if rows else []
    if columns is not None and header != list(columns):
        raise InputError(f"{path}: the header must be '{','.join(columns)}'")
    missing = [c for c in required if c not in header]
    if not header or missing:
        raise InputError(f"{path}: the header misses the column '{(missing or ['?'])[0]}'")
    data = []
    for number, row in enumerate(rows[1:], start=1):
        if not row or all(not c.strip() for c in row):
            continue
        if len(row) != len(header):
            raise InputError(f"{path}: row {number} has {len(row)} values, not {len(header)}")
        try:
            values = [float(c) for c in row]
        except ValueError:
            raise InputError(f"{path}: row {number} has a value that is not a number") from None
        if finite:
            bad = [header[i] for i, v in enumerate(values) if not np.isfinite(v)]
            if bad:
                raise InputError(f"{path}: row {number} has a non-finite {bad[0]}")
        data.append(values)
    if not data:
        raise InputError(f"{path}: no rows under the header")
    return header, np.array(data, dtype=float)
