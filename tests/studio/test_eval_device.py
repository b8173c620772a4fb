"""`omniguide eval --device cpu` is the run without the flag, and results.json says the device."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from studio.cli import main

# What depends on the machine's speed, not on the episode.
CLOCKED = {"seconds", "trials_per_minute", "command", "wall_s", "control_hz", "sampling_ms"}
CLOCKED |= {"timings", "replan_ms", "latency_ms"}


def unclocked(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: unclocked(v) for k, v in value.items() if k not in CLOCKED}
    if isinstance(value, list):
        return [unclocked(v) for v in value]
    return value


def run_eval(out: Path, *extra: str) -> dict[str, Any]:
    argv = ["eval", "--task", "single_pick", "--condition", "full", "--trials", "2"]
    argv += ["--seed", "3", "--workers", "1", "--out", str(out), *extra]
    assert main(argv) == 0
    return json.loads((out / "results.json").read_text())


def test_eval_on_the_cpu_gives_the_results_of_a_run_without_the_flag(tmp_path):
    plain = run_eval(tmp_path / "plain")
    on_cpu = run_eval(tmp_path / "cpu", "--device", "cpu")
    assert plain["device"] == on_cpu["device"] == "cpu"
    assert [e["seed"] for e in on_cpu["episodes"]] == [3, 4]
    assert all(e["replans"] > 0 and e["steps"] > 0 for e in on_cpu["episodes"])
    assert unclocked(on_cpu) == unclocked(plain)
