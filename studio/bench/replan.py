"""`omniguide bench replan`: what a whole re-plan costs, unguided and guided, per shipped scene.

A re-plan is what studio.control.rollout.run_episode times around the planner
(studio.control.rollout.replan): the policy's context from the world's observation, the decoder, and
planner.plan(), which for the guided planner perceives the scene, builds the field, runs any
look-ahead and samples. The unguided planner is studio.control.rollout.BasePlanner; the guided one
is what `omniguide eval --task NAME --condition full` runs (studio.eval.runner.trial_planner with
the task's default config), the bundled policy in both, the scene at seed 0 and the sampling seeded
with 0 as eval's first trial.

Each repeat builds a fresh planner (not timed), so every repeat is an episode's first re-plan at
that state: the field is built, not taken from the planner's cache. The two planners are timed in
turns, repeat by repeat, after one warm-up round, so a change in the machine's load hits both
alike. Each scene is measured at its start state and again after the unguided plan's first
EXECUTE actions ran (`later`). A checkpoint that keeps its first mode imagines only at an
episode's first guided re-plan, so for it the later state is also timed with a guided planner
past that choice (`kept`): it planned once at that state, untimed, and its field cache was then
emptied, so the timed re-plan perceives and builds the field as a re-plan of a moved scene does.
"""

from __future__ import annotations

import hashlib
import os
import platform
import statistics
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from energies.field_cache import FieldCache
from studio.bench import run_and_report, torch_threads
from studio.configs import default_config
from studio.control.mode_choice import forget_imagined
from studio.control.rollout import EXECUTE, BasePlanner, Plan, Planner, replan, robot_model
from studio.eval.runner import trial_planner
from studio.policies.checkpoint import load_policy
from studio.policies.network import BasePolicy
from studio.sim.scene import Scene, load_named, shipped_scenes
from studio.sim.world import World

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
            forget_imagined()  # and no look-ahead of an earlier repeat is taken again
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


def past_first_choice(make: Callable[[], Planner], world: World, policy: BasePolicy) -> Planner:
    """A planner from `make` that has planned once at `world` (its mode chosen), field emptied."""
    planner = make()
    robot = robot_model(world.scene)
    replan(world, policy, planner, robot, torch.Generator().manual_seed(SEED))
    planner.fields = FieldCache()  # type: ignore[attr-defined]  # a GuidedPlanner's
    return planner


def _ms(value: float) -> float:
    """A time as kept in the report, to 10 µs: the medians are those of the kept repeats."""
    return round(value, 2)


def chunk_digest(actions: np.ndarray) -> str:
    """sha256 of a chunk's float32 bytes: the same digest is the same chunk to the bit."""
    return hashlib.sha256(np.ascontiguousarray(actions, dtype=np.float32).tobytes()).hexdigest()


def summary(measured: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """(figures, repeats): the medians of the repeats (whole re-plan and each part, as
    `{kind}_ms` and `{kind}_{part}_ms`), their ratio and the guided chunk's digest; and the
    repeats themselves, by the same names."""
    repeats: dict[str, list[float]] = {}
    for kind in PLANNERS:
        repeats[f"{kind}_ms"] = [_ms(v) for v in measured["totals"][kind]]
        for part, values in measured["parts"][kind].items():
            repeats[f"{kind}_{part}_ms"] = [_ms(v) for v in values]
    figures: dict[str, Any] = {name: statistics.median(v) for name, v in repeats.items()}
    figures = {
        "unguided_ms": figures["unguided_ms"],
        "guided_ms": figures["guided_ms"],
        "ratio": figures["guided_ms"] / figures["unguided_ms"],
        **{k: v for k, v in figures.items() if k not in ("unguided_ms", "guided_ms")},
    }
    digests = {chunk_digest(c) for c in measured["chunks"]["guided"]}
    figures["guided_chunk_sha256"] = chunk_digest(measured["chunks"]["guided"][0])[:16]
    figures["guided_chunk_same_every_repeat"] = len(digests) == 1
    return figures, repeats


def measure_scene(
    name: str,
    policy: BasePolicy,
    repeats: int,
    later: bool = True,
    device: str = "cpu",
    one_thread: bool = True,
) -> dict[str, Any]:
    """One scene: {"start": (figures, repeats)}; with `one_thread` the same on one torch thread
    ("start_one_thread", as eval's trials run); with `later` the same for the state EXECUTE
    control steps in (the unguided plan's first actions executed), with its "steps"."""
    scene = load_named(name, SEED)
    makers = planners(name, scene, policy)
    out: dict[str, Any] = {}
    with World(scene) as world:
        out["start"] = summary(timed_replans(world, policy, makers, repeats, device))
        if one_thread:
            with torch_threads(1):
                out["start_one_thread"] = summary(
                    timed_replans(world, policy, makers, repeats, device)
                )
        if later:
            robot = robot_model(scene, device)
            plan: Plan = replan(
                world, policy, BasePlanner(policy), robot, torch.Generator().manual_seed(SEED)
            )
            for action in plan.actions[:EXECUTE]:
                world.apply(action)
            figures, kept = summary(timed_replans(world, policy, makers, repeats, device))
            out["later"] = ({"steps": world.step_count, **figures}, kept)
            if policy.keeps_first_mode:
                chosen = {
                    "unguided": makers["unguided"],
                    "guided": lambda: past_first_choice(makers["guided"], world, policy),
                }
                figures, kept = summary(timed_replans(world, policy, chosen, repeats, device))
                out["kept"] = ({"steps": world.step_count, **figures}, kept)
    return out


def run(
    repeats: int = 20,
    scenes: list[str] | None = None,
    later: bool = True,
    device: str = "cpu",
    progress: Callable[[str], None] | None = None,
    one_thread: bool = True,
) -> dict[str, Any]:
    """Every shipped scene (or `scenes`); a scene that fails to run is reported with its error.

    "scenes" (the start states, on torch's threads as the process has them), "one_thread" (the
    start states on one thread) and "later" hold one flat record of figures per scene;
    "repeats_ms" every repeat behind them, by scene, state and the same names."""
    policy = load_policy().to(device)
    report: dict[str, Any] = {
        "what": "a whole re-plan (observation, context, decoder, planner.plan: perception, field, "
        "look-ahead, sampling) of the bundled policy, unguided (BasePlanner) and guided (eval's "
        "`full` with the task's default config), median of the repeats after a warm-up, a fresh "
        "planner per repeat (the field built every time), scene and sampling seed 0; `later`: "
        f"the same after the unguided plan's first {EXECUTE} actions ran; `one_thread`: the start "
        "state on one torch thread, as eval's trials run; `kept` (a checkpoint that keeps its "
        "first mode): the later state with a guided planner past its first choice, its field "
        "built again",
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
        "one_thread": {},
        "later": {},
        "kept": {},
        "repeats_ms": {},
    }
    for name in scenes if scenes is not None else shipped_scenes():
        try:
            measured = measure_scene(name, policy, repeats, later, device, one_thread)
        except Exception as error:  # any scene that cannot run is reported, the others go on
            report["scenes"][name] = {"error": f"{type(error).__name__}: {error}"}
        else:
            report["scenes"][name] = measured["start"][0]
            if "start_one_thread" in measured:
                report["one_thread"][name] = measured["start_one_thread"][0]
            if "later" in measured:
                report["later"][name] = measured["later"][0]
            if "kept" in measured:
                report["kept"][name] = measured["kept"][0]
            report["repeats_ms"][name] = {state: kept for state, (_, kept) in measured.items()}
        if progress is not None:
            progress(name)
    for key, state in (("ratios", "scenes"), ("kept_ratios", "kept")):
        ratios = [s["ratio"] for s in report[state].values() if "ratio" in s]
        if ratios:
            report[key] = {
                "median": statistics.median(ratios),
                "worst": max(ratios),
                "met": all(r <= TARGET_RATIO for r in ratios) and max(ratios) <= TARGET_WORST_RATIO,
            }
    return report


def _biggest(figures: dict[str, Any], count: int = 2) -> str:
    """The guided re-plan's largest parts, from its `guided_{part}_ms` figures."""
    parts = {
        k.removeprefix("guided_").removesuffix("_ms"): v
        for k, v in figures.items()
        if k.startswith("guided_") and k.endswith("_ms") and k != "guided_ms"
    }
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
        states = [("start", scene)]
        if name in report["one_thread"]:
            states.append(("1 thr", report["one_thread"][name]))
        if name in report["later"]:
            states.append((f"+{report['later'][name]['steps']}", report["later"][name]))
        if name in report.get("kept", {}):
            states.append(("kept", report["kept"][name]))
        for state, s in states:
            print(
                f"{name:22s} {state:>6s} {s['unguided_ms']:12.1f} {s['guided_ms']:10.1f} "
                f"{s['ratio']:7.2f}  {_biggest(s)}"
            )
    for key, what in (("ratios", "start"), ("kept_ratios", "kept")):
        if key in report:
            r = report[key]
            verdict = "met" if r["met"] else "MISSED"
            print(
                f"{what}: target guided <= {TARGET_RATIO:.0f}x unguided (<= "
                f"{TARGET_WORST_RATIO:.0f}x worst): median {r['median']:.2f}x, worst "
                f"{r['worst']:.2f}x: {verdict}"
            )


def main(json_path: str | None, repeats: int, overwrite: bool, device: str = "cpu") -> int:
    """`omniguide bench replan` (studio.cli refuses --device cuda without CUDA before this)."""

    def measure() -> dict[str, Any]:
        return run(repeats, device=device, progress=lambda name: print(f"measured {name}"))

    return run_and_report(measure, print_report, json_path, overwrite)
