"""Where the shipped data and the user's files are: the one place that builds those paths.

Shipped data (scenes/*.json, *.ply and recordings/*.json) lives in the checkout's top-level
folders, which stay the sources: an editable install reads them there, so edits take effect. A
wheel carries copies under studio/data/ (setup.py's build step puts them there).

User files (the studio session, saved wrist paths, guidance configs saved beside a scene, eval
results) go under the user data directory: $OMNIGUIDE_HOME, else ~/.omniguide (`omniguide
--data-dir DIR` sets OMNIGUIDE_HOME for the command and its workers); never into the package.
Reading looks in the user directory first, then in the shipped data.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Literal

HOME_ENV = "OMNIGUIDE_HOME"
Folder = Literal["scenes", "recordings"]

_PACKAGE = Path(__file__).resolve().parent
_PACKAGED_DATA = _PACKAGE / "data"


def checkout_root() -> Path | None:
    """The source checkout this package runs from (an editable install), else None."""
    root = _PACKAGE.parent
    if (root / "pyproject.toml").is_file() and (root / "scenes").is_dir():
        return root
    return None


def shipped_dir(folder: Folder) -> Path:
    """A folder of shipped data: the checkout's top-level one, else the wheel's copy."""
    root = checkout_root()
    return root / folder if root is not None else _PACKAGED_DATA / folder


def scenes_dir() -> Path:
    return shipped_dir("scenes")


def recordings_dir() -> Path:
    return shipped_dir("recordings")


def user_dir() -> Path:
    """The user data directory ($OMNIGUIDE_HOME, else ~/.omniguide); not created here."""
    chosen = os.environ.get(HOME_ENV)
    return Path(chosen).expanduser() if chosen else Path.home() / ".omniguide"


def user_folder(folder: Folder) -> Path:
    """Where the user's own files of `folder` are written (user_dir()/scenes, .../recordings)."""
    return user_dir() / folder


def session_file() -> Path:
    return user_dir() / "studio_session.json"


def results_dir(name: str) -> Path:
    return user_dir() / "results" / name


def find(folder: Folder, file_name: str) -> Path | None:
    """`file_name` in the user's `folder`, else in the shipped one, else None."""
    for directory in (user_folder(folder), shipped_dir(folder)):
        path = directory / file_name
        if path.is_file():
            return path
    return None


def names(folder: Folder, suffix: str = ".json", exclude: str | None = None) -> list[str]:
    """The names (file names less `suffix`) in the user's and the shipped `folder`, sorted,
    leaving out files whose name ends with `exclude`."""
    found: set[str] = set()
    for directory in (user_folder(folder), shipped_dir(folder)):
        for path in directory.glob(f"*{suffix}"):
            if path.is_file() and not (exclude and path.name.endswith(exclude)):
                found.add(path.name.removesuffix(suffix))
    return sorted(found)
