"""Support coverage, the precondition of guidance: does the base policy ever do it right?

Guidance can only choose among behaviours the prior already has. For each scene and seed, M
closed-loop base episodes with different sampling noise are run; a seed is covered when at least
one of them is both successful and safe. Sample k of scene seed s is sampled with noise seed
s + 100000·k, so sample 0 is eval's own base episode of that seed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from energies.config import GuidanceConfig
from energies.files import write_atomically
from studio.eval.rates import rate
from studio.eval.runner import Progress, Trial, run_trials

NOISE_STRIDE = 100_000


def coverage_trials(
    tasks: tuple[str, ...],
    seeds: range,
    samples: int,
    checkpoint: str | None = None,
    device: str = "cpu",
) -> list[Trial]:
    config = GuidanceConfig().to_json()  # base episodes use no guidance
    return [
        Trial(task, "base", seed, config, "", checkpoint, seed + NOISE_STRIDE * k, device)
        for task in tasks
        for seed in seeds
        for k in range(samples)
    ]


def summarise_coverage(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """Per task: the seeds, how many of each seed's episodes were safe successes, and the covered
    fraction (at least one) with its Wilson interval."""
    tasks: dict[str, dict[int, list[bool]]] = {}
    for e in episodes:
        good = bool(e["success"]) and bool(e["safe"])
        tasks.setdefault(e["task"], {}).setdefault(int(e["seed"]), []).append(good)
    out: dict[str, Any] = {}
    for task, seeds in tasks.items():
        covered = [{"covered": any(v)} for v in seeds.values()]
        out[task] = {
            "seeds": len(seeds),
            "samples": max(len(v) for v in seeds.values()),
            "coverage": rate(covered, "covered"),
            "episode_safe_success": rate([{"ok": ok} for v in seeds.values() for ok in v], "ok"),
            "safe_successes_per_seed": {str(s): sum(v) for s, v in sorted(seeds.items())},
        }
    return out


def markdown(summary: dict[str, Any]) -> str:
    lines = [
        "| scene | seeds | episodes per seed | covered seeds (95% CI) | safe success per episode |",
        "|---|---|---|---|---|",
    ]
    for task, row in summary.items():
        c, e = row["coverage"], row["episode_safe_success"]
        lines.append(
            f"| {task} | {row['seeds']} | {row['samples']} | {c['rate']:.0%} "
            f"[{c['ci95'][0]:.0%}, {c['ci95'][1]:.0%}] | {e['rate']:.0%} |"
        )
    return "\n".join(lines) + "\n"


def run(
    tasks: tuple[str, ...],
    seeds: range,
    samples: int,
    out: Path,
    workers: int,
    ray: str | None,
    checkpoint: str | None,
    overwrite: bool,
    command: str,
    device: str = "cpu",
) -> dict[str, Any]:
    target = out / "coverage.json"
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists; pass --overwrite to replace it")
    trials = coverage_trials(tasks, seeds, samples, checkpoint, device)
    progress = Progress(len(trials))
    episodes = run_trials(trials, workers, ray, progress)
    seconds = progress.close()
    summary = summarise_coverage(episodes)
    report = {
        "command": command,
        "device": device,
        "seconds": seconds,
        "tasks": summary,
        "episodes": episodes,
    }
    write_atomically(target, json.dumps(report, indent=1) + "\n", overwrite=True)
    print(markdown(summary))
    print(f"wrote {target}")
    return report
