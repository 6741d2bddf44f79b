"""Where the shipped robot descriptions and the example-robot-data models live on disk."""

from __future__ import annotations

import importlib.metadata
import os
from functools import cache
from pathlib import Path

from npfield_wb.errors import NPFieldError

_PACKAGE_DIR = Path(__file__).resolve().parent


def _shipped_dir(name: str) -> Path:
    # A wheel carries the folder inside the package; a source checkout has it at the root.
    for candidate in (_PACKAGE_DIR / name, _PACKAGE_DIR.parent / name):
        if candidate.is_dir():
            return candidate
    raise NPFieldError(f"the shipped '{name}' folder is missing next to {_PACKAGE_DIR}")


def robots_dir() -> Path:
    """Folder holding the project's URDF/SRDF files (`robots/` of the source tree)."""
    return _shipped_dir("robots")


def data_dir() -> Path:
    """Folder holding small shipped data (`data/` of the source tree)."""
    return _shipped_dir("data")


@cache
def example_robot_data_share() -> Path:
    """The `share` folder under which `example-robot-data/robots/...` is installed.

    Pinocchio resolves `package://example-robot-data/...` against this folder. It is located from
    the installed distribution's file list, not from the loaders' build-time constant, which
    points at the folder the wheel was built in.
    """
    marker = "example-robot-data/robots/ur_description/urdf/ur5_robot.urdf"
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError as exc:
        raise NPFieldError("the 'example-robot-data' package is not installed") from exc
    for file in dist.files or ():
        if str(file).endswith(marker):
            path = Path(dist.locate_file(file)).resolve()
            return Path(str(path)[: -len(marker)].rstrip("/"))
    raise NPFieldError("example-robot-data is installed but has no UR5 description")


def ur5_description_dir() -> Path:
    """`.../example-robot-data/robots/ur_description` of the installed example-robot-data."""
    return example_robot_data_share() / "example-robot-data" / "robots" / "ur_description"


def cache_dir() -> Path:
    """Where compiled solver code is kept between runs.

    `$NPFIELD_WB_CACHE` when set, else `$XDG_CACHE_HOME/npfield-wb`, else `~/.cache/npfield-wb`.
    """
    if os.environ.get("NPFIELD_WB_CACHE"):
        return Path(os.environ["NPFIELD_WB_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "npfield-wb"
