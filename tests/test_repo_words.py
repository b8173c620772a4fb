"""The repository speaks of what the code does, not of how it was made or where it was run.

No tracked file names a working session, a stop, an issue or a continuous-integration run, and
none holds an absolute path of the machine a run was made on (an output folder, a checkout). The
patterns are built from pieces so that this file does not match them itself.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SESSION = "sess" + "ion"
PROCESS = re.compile(
    "|".join(
        (
            SESSION + r" [0-9]+",
            SESSION + r"_[0-9]+",
            r"\bC" + r"I runs?\b",
            r"\biss" + r"ue [0-9]+",
            "closing" + " note",
            "this" + " stop",
        )
    ),
    re.IGNORECASE,
)
MACHINE = re.compile(
    "|".join(
        (
            "/wo" + "rk/[a-z]",
            "/tm" + "p/[a-z_]+[0-9]",
            "/ro" + "ot/",
            "/ho" + "me/[a-z]",
        )
    )
)


def tracked_text_files() -> list[Path]:
    try:
        listed = subprocess.run(
            ["git", "ls-files", "-z"], cwd=ROOT, capture_output=True, check=True
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    files = []
    for name in listed.decode().split("\0"):
        path = ROOT / name
        if name and path.is_file() and b"\0" not in path.read_bytes()[:8192]:
            files.append(path)
    return files


def offending_lines(pattern: re.Pattern[str]) -> list[str]:
    found = []
    for path in tracked_text_files():
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if pattern.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:120]}")
    return found


def test_the_patterns_catch_what_they_are_for() -> None:
    assert PROCESS.search("measured in " + SESSION + " 25")
    assert PROCESS.search("a C" + "I run beside them")
    assert MACHINE.search("--out /t" + "mp/exp1/results")
    assert not PROCESS.search("the studio's " + SESSION + " file")
    assert not MACHINE.search("studio/policies/checkpoints/modes_mlp.pt")


def test_no_tracked_file_speaks_of_sessions_stops_issues_or_ci_runs() -> None:
    assert offending_lines(PROCESS) == []


def test_no_tracked_file_holds_a_machine_path() -> None:
    assert offending_lines(MACHINE) == []
