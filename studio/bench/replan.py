"""`omniguide bench replan`: what a whole re-plan costs, unguided and guided, per shipped scene.

A re-plan is what studio.rollout.run_episode times around the planner (studio.rollout.replan):
the policy's context from the world's observation, the decoder, and planner.plan(), which for the
guided planner perceives the scene, builds the field, runs any look-ahead and samples. The
unguided planner is studio.rollout.BasePlanner; the guided one is what
`omniguide eval --task NAME --condition full` runs (studio.eval.runner.trial_planner with the
task's default config), the bundled policy in both, the scene at seed 0 and the sampling seeded
with 0 as eval's first trial.

Each repeat builds a fresh planner (not timed), so every repeat is an episode's first re-plan at
that state: the field is built, not taken from the planner's cache. The two planners are timed in
turns, repeat by repeat, after one warm-up round, so a change in the machine's load hits both
alike. Each scene is measured at its start state and again after the unguided plan's first
EXECUTE actions ran (`later`).
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from studio.bench import run_and_report
from studio.eval.experiments import default_config
from studio.eval.runner import trial_planner
from studio.policies.checkpoint import load_policy
from studio.policies.network import BasePolicy
from studio.rollout import EXECUTE, BasePlanner, Plan, Planner, replan, robot_model
from studio.scene import Scene, load_named, shipped_scenes
from studio.world import World

SEED = 0  # the scene's seed and the sampling's, as eval's first trial
TARGET_RATIO = 2.0  # guided over unguided, per scene (the aim)
TARGET_WORST_RATIO = 3.0  # in the worst scene
PLANNERS = ("unguided", "guided")


def planners(name: str, scene: Scene, policy: BasePolicy) -> dict[str, Callable[[], Planner]]:
    """Makers of the two planners for scene `name`: the base policy unguided, and eval's `full`."""
    config = default_config(name, policy.conditioned)
    return {
        "unguided": lambda: BasePlanner(policy),
        "guided": lambda: trial_planner(name, scene, "full", policy, config),
    }


def timed_replans(
    world: World,
    policy: BasePolicy,
    makers: dict[str, Callable[[], Planner]],
    repeats: int,
    device: str = "cpu",
) -> dict[str, Any]:
    """Each planner's re-plan of `world` as it stands, `repeats` times in turns after a warm-up:
    the whole re-plan's ms, each part's (Plan.timings) and the chunk, per repeat."""
    robot = robot_model(world.scene, device)
    totals: dict[str, list[float]] = {k: [] for k in makers}
    parts: dict[str, dict[str, list[float]]] = {k: {} for k in makers}
    chunks: dict[str, list[np.ndarray]] = {k: [] for k in makers}
    for round_ in range(repeats + 1):
        for kind, make in makers.items():
            planner = make()  # fresh: its field cache and look-ahead state start empty
            generator = torch.Generator().manual_seed(SEED)
            start = time.perf_counter()
            plan = replan(world, policy, planner, robot, generator)
            ms = (time.perf_counter() - start) * 1e3
            if round_ == 0:  # the warm-up
                continue
            totals[kind].append(ms)
            for part, value in plan.timings.items():
                parts[kind].setdefault(part, []).append(float(value))
            chunks[kind].append(plan.actions)
    return {"totals": totals, "parts": parts, "chunks": chunks}


def summary(measured: dict[str, Any]) -> dict[str, Any]:
    """Medians of the repeats (whole re-plan and each part), their ratio, and the raw repeats."""
    out: dict[str, Any] = {}
    for kind in PLANNERS:
        out[f"{kind}_ms"] = statistics.median(measured["totals"][kind])
    out["ratio"] = out["guided_ms"] / out["unguided_ms"]
    for kind in PLANNERS:
        out[f"{kind}_parts_ms"] = {
            part: statistics.median(values) for part, values in measured["parts"][kind].items()
        }
    chunks = measured["chunks"]["guided"]
    out["guided_chunk"] = np.asarray(chunks[0], dtype=np.float64).tolist()  # (H, 8) robot units
    out["guided_chunk_same_every_repeat"] = all(np.array_equal(c, chunks[0]) for c in chunks)
    out["repeats"] = {f"{kind}_ms": measured["totals"][kind] for kind in PLANNERS} | {
        f"{kind}_parts_ms": measured["parts"][kind] for kind in PLANNERS
    }
    return out


def measure_scene(
    name: str, policy: BasePolicy, repeats: int, later: bool = True, device: str = "cpu"
) -> dict[str, Any]:
    """One scene: its start state, then (with `later`) the state EXECUTE control steps in."""
    scene = load_named(name, SEED)
    makers = planners(name, scene, policy)
    with World(scene) as world:
        result = summary(timed_replans(world, policy, makers, repeats, device))
        if later:
            robot = robot_model(scene, device)
            plan: Plan = replan(
                world, policy, BasePlanner(policy), robot, torch.Generator().manual_seed(SEED)
            )
            for action in plan.actions[:EXECUTE]:
                world.apply(action)
            steps = world.step_count
            result["later"] = {
                "steps": steps,
                **summary(timed_replans(world, policy, makers, repeats, device)),
            }
    return result


def run(
    repeats: int = 20,
    scenes: list[str] | None = None,
    later: bool = True,
    device: str = "cpu",
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every shipped scene (or `scenes`); a scene that fails to run is reported with its error."""
    policy = load_policy().to(device)
    report: dict[str, Any] = {
        "what": "a whole re-plan (observation, context, decoder, planner.plan: perception, field, "
        "look-ahead, sampling) of the bundled policy, unguided (BasePlanner) and guided (eval's "
        "`full` with the task's default config), median of the repeats after a warm-up, a fresh "
        "planner per repeat (the field built every time), scene and sampling seed 0",
        "repeats": repeats,
        "device": device,
        "machine": {
            "cpus": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "torch": torch.__version__,
            "python": platform.python_version(),
        },
        "targets": {"ratio": TARGET_RATIO, "worst_ratio": TARGET_WORST_RATIO},
        "scenes": {},
    }
    for name in scenes if scenes is not None else shipped_scenes():
        try:
            report["scenes"][name] = measure_scene(name, policy, repeats, later, device)
        except Exception as error:  # any scene that cannot run is reported, the others go on
            report["scenes"][name] = {"error": f"{type(error).__name__}: {error}"}
        if progress is not None:
            progress(name)
    ratios = [s["ratio"] for s in report["scenes"].values() if "ratio" in s]
    if ratios:
        report["ratios"] = {
            "median": statistics.median(ratios),
            "worst": max(ratios),
            "met": all(r <= TARGET_RATIO for r in ratios) and max(ratios) <= TARGET_WORST_RATIO,
        }
    return report


def _biggest(parts: dict[str, float], count: int = 2) -> str:
    top = sorted(parts.items(), key=lambda item: -item[1])[:count]
    return ", ".join(f"{name} {ms:.0f}" for name, ms in top)


def print_report(report: dict[str, Any]) -> None:
    machine = report["machine"]
    print(
        f"re-plan benchmark  ({report['device']}, torch {machine['torch']}, "
        f"{machine['torch_threads']} threads, {machine['cpus']} CPUs, "
        f"median of {report['repeats']} repeats)"
    )
    print(
        f"{'scene':22s} {'state':>6s} {'unguided ms':>12s} {'guided ms':>10s} {'ratio':>7s}  "
        "biggest guided parts (ms)"
    )
    for name, scene in report["scenes"].items():
        if "error" in scene:
            print(f"{name:22s} not measured: {scene['error']}")
            continue
        states = [("start", scene)] + (
            [(f"+{scene['later']['steps']}", scene["later"])] if "later" in scene else []
        )
        for state, s in states:
            print(
                f"{name:22s} {state:>6s} {s['unguided_ms']:12.1f} {s['guided_ms']:10.1f} "
                f"{s['ratio']:7.2f}  {_biggest(s['guided_parts_ms'])}"
            )
    if "ratios" in report:
        r = report["ratios"]
        verdict = "met" if r["met"] else "MISSED"
        print(
            f"target guided <= {TARGET_RATIO:.0f}x unguided (<= {TARGET_WORST_RATIO:.0f}x worst): "
            f"median {r['median']:.2f}x, worst {r['worst']:.2f}x: {verdict}"
        )


def main(json_path: str | None, repeats: int, overwrite: bool, device: str = "cpu") -> int:
    """`omniguide bench replan` (studio.cli refuses --device cuda without CUDA before this)."""

    def measure() -> dict[str, Any]:
        return run(repeats, device=device, progress=lambda name: print(f"measured {name}"))

    return run_and_report(measure, print_report, json_path, overwrite)
