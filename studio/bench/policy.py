"""`omniguide bench policy`: what the unguided base policy does, in closed loop.

Each trial is a seeded randomisation of a shipped scene, executed 8 of 16 actions per re-plan.
Reported per scene: success (the intended object or drawer), achieved any (some candidate lifted or
some drawer opened), which one was achieved, safety (no contact with static geometry) and, where
there are several candidates, mode commitment ("one aim": every re-plan's chunk ended nearest the
same object), each with a 95% Wilson interval.
"""

from __future__ import annotations

import time
from collections import Counter
from functools import partial
from typing import Any

from studio.bench import run_and_report
from studio.control.rollout import run_episode
from studio.eval.rates import rate
from studio.eval.rates import wilson as wilson  # where the tests and older callers name it
from studio.policies.checkpoint import load_policy
from studio.sim.scene import load_named
from studio.workers import one_thread_pool

SCENES = ("single_pick", "multi_choice", "drawer", "clutter_pick", "shelf_reach")


_POLICY = None
_CHECKPOINT: str | None = None


def _trial(job: tuple[str, int]) -> dict[str, Any]:
    global _POLICY
    if _POLICY is None:
        _POLICY = load_policy(_CHECKPOINT)
    scene_name, seed = job
    return run_episode(load_named(scene_name, seed), seed, _POLICY).as_dict()


def run(
    trials: int,
    seed: int,
    scenes: tuple[str, ...] = SCENES,
    workers: int = 2,
    checkpoint: str | None = None,
) -> dict[str, Any]:
    global _CHECKPOINT
    _CHECKPOINT = checkpoint
    jobs = [(name, seed + k) for name in scenes for k in range(trials)]
    start = time.perf_counter()
    with one_thread_pool(workers) as pool:
        episodes = pool.map(_trial, jobs, chunksize=2)
    seconds = time.perf_counter() - start
    report: dict[str, Any] = {"trials": trials, "seed": seed, "seconds": seconds, "scenes": {}}
    for name in scenes:
        mine = [e for e in episodes if e["scene"] == name]
        for e in mine:
            e["achieved_any"] = e["achieved"] is not None
        report["scenes"][name] = {
            "success": rate(mine, "success"),
            "achieved_any": rate(mine, "achieved_any"),
            "safe": rate(mine, "safe"),
            "achieved": dict(Counter(str(e["achieved"]) for e in mine)),
            "committed": _commitment(mine),
            "episodes": mine,
        }
    return report


def _commitment(episodes: list[dict[str, Any]]) -> dict[str, Any] | None:
    """How often every executed chunk of an episode aimed at one object (studio.control.rollout
    EpisodeResult.aims); None for scenes with a single candidate."""
    judged = [e for e in episodes if e["committed"] is not None]
    return rate(judged, "committed") if judged else None


def print_report(report: dict[str, Any]) -> None:
    print(
        f"base policy, closed loop, {report['trials']} trials per scene from seed {report['seed']} "
        f"({report['seconds']:.0f} s)"
    )
    keys = ("success", "achieved_any", "safe", "committed")
    header = ("success", "achieved any", "safe", "one aim")
    print(f"{'scene':14s} " + " ".join(f"{h:>16s}" for h in header) + "  achieved")
    for name, r in report["scenes"].items():
        cells = []
        for key in keys:
            if r[key] is None:
                cells.append("-")
                continue
            lo, hi = r[key]["ci95"]
            cells.append(f"{r[key]['rate']:5.0%} [{lo:.0%},{hi:.0%}]")
        print(f"{name:14s} " + " ".join(f"{c:>16s}" for c in cells) + f"  {r['achieved']}")


def main(
    trials: int, seed: int, json_path: str | None, overwrite: bool, checkpoint: str | None
) -> int:
    measure = partial(run, trials, seed, checkpoint=checkpoint)
    return run_and_report(measure, print_report, json_path, overwrite)
