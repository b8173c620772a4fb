"""Benchmarks: commands that print what they measured and write it to JSON."""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

from energies.files import write_atomically


@contextmanager
def torch_threads(count: int) -> Iterator[None]:
    """torch (and so the fused step's C loops) on `count` intra-op threads, restored after."""
    before = torch.get_num_threads()
    torch.set_num_threads(count)
    try:
        yield
    finally:
        torch.set_num_threads(before)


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
