"""Benchmarks: commands that print what they measured and write it to JSON."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from energies.files import write_atomically


def run_and_report(
    measure: Callable[[], dict[str, Any]],
    show: Callable[[dict[str, Any]], None],
    json_path: str | None,
    overwrite: bool,
) -> int:
    """Refuses an existing --json file before measuring, prints the report, writes it atomically."""
    if json_path and Path(json_path).exists() and not overwrite:
        raise FileExistsError(f"{json_path}: exists; pass --overwrite to replace it")
    report = measure()
    show(report)
    if json_path:
        write_atomically(json_path, json.dumps(report, indent=1) + "\n", overwrite=overwrite)
        print(f"wrote {json_path}")
    return 0
