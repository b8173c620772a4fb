"""Runs evaluation trials in worker processes (or as Ray tasks) and summarises them.

A trial is one closed-loop episode: (task, condition, seed, guidance config as JSON, label). The
label tells apart runs of one condition with different configs (the sensitivity sweep's weights).
"""

from __future__ import annotations

import json
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from energies.config import GuidanceConfig, from_json
from studio.control.rollout import EXECUTE, Planner, run_episode
from studio.eval.conditions import make_planner
from studio.eval.experiments import recording_path
from studio.eval.rates import rate
from studio.policies.checkpoint import load_policy
from studio.policies.network import BasePolicy
from studio.sim.scene import DRAWERS, Scene, load_named
from studio.workers import one_thread_pool
from studio.wrist.path import load as load_wrist_path


@dataclass(frozen=True)
class Trial:
    task: str
    condition: str
    seed: int
    config: dict[str, Any]  # a guidance config's JSON
    label: str = ""
    checkpoint: str | None = None
    noise_seed: int | None = None  # the sampling's seed, if not the scene's (support coverage)
    device: str = "cpu"  # where the policy, the field, the robot model and the sampler run


_POLICIES: dict[tuple[str | None, str], Any] = {}


def trial_planner(
    task: str, scene: Scene, condition: str, policy: BasePolicy, config: GuidanceConfig
) -> Planner:
    """The planner a trial of `task` under `condition` runs on `scene` (already randomised):
    studio.eval.conditions.make_planner with the task's wrist path (the drawer's recording)."""
    drawer = scene.task.drawer if scene.task.kind == "drawer" else None
    recording = recording_path(task, drawer)
    path = load_wrist_path(recording) if recording is not None else None
    return make_planner(condition, policy, config, path, EXECUTE)


def run_trial(trial: Trial) -> dict[str, Any]:
    """One episode; the policy is loaded once per process (and device)."""
    key = (trial.checkpoint, trial.device)
    if key not in _POLICIES:
        torch.set_num_threads(1)  # one trial per core
        _POLICIES[key] = load_policy(trial.checkpoint).to(trial.device)
    policy = _POLICIES[key]
    scene = load_named(trial.task, trial.seed)
    config = from_json(trial.config, f"<config of {trial.task}/{trial.condition}>")
    planner = trial_planner(trial.task, scene, trial.condition, policy, config)
    result = run_episode(
        scene, trial.seed, policy, planner, noise_seed=trial.noise_seed, device=trial.device
    )
    episode = result.as_dict()
    episode.update(
        condition=trial.condition, task=trial.task, label=trial.label, noise_seed=trial.noise_seed
    )
    return episode


def trial_key(t: Trial | dict[str, Any]) -> tuple:
    """What tells one trial from another, for a Trial or its episode dict."""
    get = t.get if isinstance(t, dict) else lambda k: getattr(t, k)
    return (get("task"), get("condition"), get("label"), get("seed"), get("noise_seed"))


def run_trial_or_error(trial: Trial) -> dict[str, Any]:
    """run_trial, or, if it raises (a policy that fails or returns NaN), that trial's error as
    an episode marked "error", so the other trials go on."""
    try:
        return run_trial(trial)
    except Exception as error:  # any failure of one trial is that trial's result
        return {
            "task": trial.task,
            "condition": trial.condition,
            "label": trial.label,
            "seed": trial.seed,
            "noise_seed": trial.noise_seed,
            "error": f"{type(error).__name__}: {error}",
            "success": False,
            "safe": False,
        }


def _local(trials: list[Trial], workers: int) -> Iterator[dict[str, Any]]:
    if workers <= 1:
        yield from map(run_trial_or_error, trials)
        return
    # CUDA does not survive a fork of a process that touched it: CUDA trials start fresh ones.
    start = "spawn" if any(t.device != "cpu" for t in trials) else "fork"
    with one_thread_pool(workers, start) as pool:
        yield from pool.imap_unordered(run_trial_or_error, trials)


def _ray(trials: list[Trial], address: str) -> Iterator[dict[str, Any]]:
    import ray  # optional: only for --ray

    if not ray.is_initialized():
        if address == "local":
            ray.init(include_dashboard=False, log_to_driver=False)
        else:
            ray.init(address=address, log_to_driver=False)
    remote = ray.remote(run_trial_or_error)
    pending = [remote.remote(t) for t in trials]
    while pending:
        done, pending = ray.wait(pending, num_returns=1)
        yield ray.get(done[0])


def run_trials(
    trials: list[Trial],
    workers: int = 2,
    ray_address: str | None = None,
    progress: Callable[[dict[str, Any]], None] | None = None,
    journal: Path | None = None,
    finished: list[dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Every trial's episode dict, in the order given (they finish in any order).

    `journal`: each episode is appended to it (one JSON line) as it finishes, so a stopped run
    loses nothing; `finished`: episodes of an earlier run of these trials (from its journal),
    not run again."""
    done = list(finished or [])
    have = {trial_key(e) for e in done}
    todo = [t for t in trials if trial_key(t) not in have]
    source = _ray(todo, ray_address) if ray_address else _local(todo, workers)
    with open(journal, "a") if journal is not None else nullcontext() as log:
        for episode in source:
            done.append(episode)
            if log is not None:
                log.write(json.dumps(episode) + "\n")
                log.flush()
            if progress is not None:
                progress(episode)
    order = {trial_key(t): i for i, t in enumerate(trials)}
    mine = [e for e in done if trial_key(e) in order]
    return sorted(mine, key=lambda e: order[trial_key(e)])


def read_journal(journal: Path) -> list[dict[str, Any]]:
    """The episodes a stopped run wrote; a line cut short by the stop is dropped."""
    episodes = []
    for line in journal.read_text().splitlines():
        try:
            episodes.append(json.loads(line))
        except json.JSONDecodeError:
            continue
    return episodes


def safe_success(episodes: list[dict[str, Any]], safe: str = "safe") -> dict[str, Any]:
    """The rate of episodes that succeeded safely (the headline): `safe` is the strict count,
    "safe_static" the lenient one (static geometry only)."""
    both = [{"safe_success": bool(e["success"]) and bool(e[safe])} for e in episodes]
    return rate(both, "safe_success")


def summarise(episodes: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (task, condition, label): success, safety and safe success with Wilson
    intervals, latency by part."""
    groups: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    errors: Counter = Counter()
    for e in episodes:
        key = (e["task"], e["condition"], e["label"])
        if "error" in e:  # a trial that failed to run has no rates; it is counted apart
            errors[key] += 1
        else:
            groups.setdefault(key, []).append(e)
    rows = []
    for (task, condition, label), mine in groups.items():
        parts = sorted({k for e in mine for k in e["timings"]})
        rows.append(
            {
                "task": task,
                "condition": condition,
                "label": label,
                "trials": len(mine),
                "success": rate(mine, "success"),
                "safe": rate(mine, "safe"),
                "safe_success": safe_success(mine),
                # the lenient count beside it (episodes from before the strict count lack it)
                **(
                    {
                        "safe_static": rate(mine, "safe_static"),
                        "safe_success_static": safe_success(mine, "safe_static"),
                    }
                    if all("safe_static" in e for e in mine)
                    else {}
                ),
                "replan_ms": float(np.mean([e["sampling_ms"] for e in mine])),
                "latency_ms": {
                    p: float(np.mean([e["timings"].get(p, 0.0) for e in mine])) for p in parts
                },
                "control_hz": float(np.mean([e["control_hz"] for e in mine])),
                "replans": float(np.mean([e["replans"] for e in mine])),
                "achieved": dict(Counter(str(e["achieved"]) for e in mine)),
                "errors": errors[(task, condition, label)],
                **({"by_drawer": by_drawer(mine)} if is_drawer_task(mine) else {}),
            }
        )
    return rows


def is_drawer_task(episodes: list[dict[str, Any]]) -> bool:
    return bool(episodes) and all(e.get("intended") in DRAWERS for e in episodes)


def by_drawer(episodes: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """A drawer task's rates per instructed drawer: guidance must not trade one drawer for the
    other, so each is judged against its own base."""
    out = {}
    for drawer in DRAWERS:
        mine = [e for e in episodes if e["intended"] == drawer]
        if mine:
            out[drawer] = {
                "trials": len(mine),
                "success": rate(mine, "success"),
                "safe": rate(mine, "safe"),
                "safe_success": safe_success(mine),
            }
    return out


class Progress:
    """A tqdm bar with the running success, safety and safe-success rates; tqdm shows the time
    left."""

    def __init__(self, total: int) -> None:
        from tqdm import tqdm

        self.bar = tqdm(total=total, unit="trial", dynamic_ncols=True)
        self.success = self.safe = self.safe_success = 0
        self.start = time.perf_counter()

    def __call__(self, episode: dict[str, Any]) -> None:
        self.success += bool(episode["success"])
        self.safe += bool(episode["safe"])
        self.safe_success += bool(episode["success"]) and bool(episode["safe"])
        n = self.bar.n + 1
        self.bar.set_postfix_str(
            f"success {self.success / n:.0%} safe {self.safe / n:.0%} "
            f"safe success {self.safe_success / n:.0%}"
        )
        self.bar.update(1)

    def close(self) -> float:
        self.bar.close()
        return time.perf_counter() - self.start
