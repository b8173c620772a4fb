"""`omniguide eval --task T --condition C --trace SEED`: one episode, every re-plan in detail.

For finding out why a figure misses: per re-plan the step, the hand, the perceived target, the
guidance energies (total, per term, of each initial candidate), the norm of the applied gradient at
every denoising step, the planned hand path and its smallest sphere clearance per waypoint; then
the contacts with the step and link where they happened. Written to trace.json and printed.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from energies.config import GuidanceConfig
from energies.files import write_atomically
from studio.control.planner import GuidedPlanner
from studio.control.rollout import EXECUTE, run_episode
from studio.eval.conditions import make_planner
from studio.eval.experiments import recording_path
from studio.policies.checkpoint import load_policy
from studio.sim.scene import load_named
from studio.wrist.path import load as load_wrist_path


def trace_episode(
    task: str,
    condition: str,
    seed: int,
    config: GuidanceConfig,
    checkpoint: str | None,
    device: str = "cpu",
) -> dict[str, Any]:
    policy = load_policy(checkpoint).to(device)
    scene = load_named(task, seed)
    drawer = scene.task.drawer if scene.task.kind == "drawer" else None
    recording = recording_path(task, drawer)
    path = load_wrist_path(recording) if recording is not None else None
    planner = make_planner(condition, policy, config, path, EXECUTE)
    if not isinstance(planner, GuidedPlanner):
        raise ValueError(f"--trace follows a guided condition, not {condition!r}")
    planner.records = []
    result = run_episode(scene, seed, policy, planner, device=device).as_dict()
    return {"task": task, "condition": condition, "episode": result, "replans": planner.records}


def show(trace: dict[str, Any]) -> None:
    e = trace["episode"]
    print(
        f"{trace['task']} / {trace['condition']} seed {e['seed']}: success {e['success']}, "
        f"safe {e['safe']}, achieved {e['achieved']}, {e['steps']} steps"
    )
    print("step  hand (m)               energy    terms                    max |g|  min clearance")
    for r in trace["replans"]:
        if r.get("frozen"):  # in the freeze zone: the base policy's own chunk, nothing to show
            print(f"{r['step']:4d}  frozen (the base policy's chunk)")
            continue
        terms = ", ".join(f"{k} {v:.3g}" for k, v in r["term_energies"].items())
        grad = max(r["step_gradient_norms"], default=0.0)
        clear = min(r["min_clearance_per_waypoint"][:EXECUTE])
        hand = np.round(r["ee"], 3).tolist()
        mode = f"  mode {tuple(r['mode'])}" if "mode" in r else ""
        print(
            f"{r['step']:4d}  {hand!s:22} {r['energy']:8.3g}  {terms:24} {grad:7.3g}  {clear:.3f}"
            f"{mode}"
        )
    for c in e["contacts"]:
        print(f"contact at step {c['step']}: {c['robot_link']} with {c['body']} at "
              f"{np.round(c['position'], 3).tolist()}")  # fmt: skip


def main(
    task: str,
    condition: str,
    seed: int,
    config: GuidanceConfig,
    checkpoint: str | None,
    out: Path,
    overwrite: bool,
    device: str = "cpu",
) -> int:
    target = out / "trace.json"
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists; pass --overwrite to replace it")
    trace = trace_episode(task, condition, seed, config, checkpoint, device)
    show(trace)
    write_atomically(target, json.dumps(trace, indent=1) + "\n", overwrite=overwrite)
    print(f"wrote {target}")
    return 0
