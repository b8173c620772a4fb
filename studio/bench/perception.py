"""`omniguide bench perception`: the ray caster against TinyRenderer, in one run, per scene.

Per scene (seed 0, the eval's guidance config for it):
- speed: the scene's three cameras rendered by each renderer, interleaved, with the robot moved
  to a new configuration (start + N(0, 0.15 rad) per joint) before each pair of captures, so the
  ray caster re-casts the arm every time as it does in a closed loop; its first capture (meshes
  built) is reported apart. Ratios: median over median, and the median of the paired ratios.
- clouds: `perceive` at the start state with each renderer (the re-plan's fused cloud, voxel size
  the field's); nearest-neighbour distances from every ray-cast point to the TinyRenderer cloud
  and back, as max, p99 and mean, and the symmetric max (Hausdorff) against one voxel; the same
  for the raw fused points (every pixel's, before down-sampling), whose max is set by the odd
  pixel on a depth edge that one renderer gives to the front surface and the other to the back.
- colour grounding: each renderer's target centre and pixel count, the object nearest each
  centre, and the distance between the centres.
- re-plan: a guided re-plan (condition `full`, perception included, each renderer) against an
  unguided one, the bundled policy on one torch thread as in eval's workers, medians.
"""

from __future__ import annotations

import os
import platform
import statistics
import time
from collections.abc import Callable
from functools import partial
from typing import Any

import numpy as np
import torch
from scipy.spatial import KDTree

from energies import JointPositionDecoder, SamplerSettings
from studio.bench import run_and_report, torch_threads
from studio.configs import default_config
from studio.control.planner import GuidedPlanner
from studio.control.rollout import BasePlanner, robot_model
from studio.eval.conditions import condition_config
from studio.perception.cloud import Region, scene_cloud
from studio.perception.perceive import perceive
from studio.perception.raycast import raycaster
from studio.perception.rendering import RENDERERS, render_all
from studio.policies.checkpoint import load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import World

SCENES = (
    "single_pick",
    "multi_choice",
    "drawer",
    "clutter_pick",
    "shelf_reach",
    "clutter_multi_choice",
    "dynamic",
    "no_harm",
)
JOINT_JITTER = 0.15  # rad: the spread of the arm's configurations between timed captures
SPEEDUP_TARGET = 5.0
REPLAN_TARGET = 3.0  # a guided re-plan with perception against an unguided one


def _stats(samples: list[float]) -> dict[str, float]:
    return {
        "median_ms": statistics.median(samples),
        "min_ms": min(samples),
        "max_ms": max(samples),
    }


def _timed(fn: Callable[[], Any]) -> float:
    start = time.perf_counter()
    fn()
    return (time.perf_counter() - start) * 1e3


def _timed_both(fn: Callable[[], Any]) -> tuple[float, float]:
    """Wall and CPU milliseconds of one call (CPU time: this process's, which the other
    processes on a shared machine do not add to; both renderers run on one thread)."""
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return (time.perf_counter() - wall) * 1e3, (time.process_time() - cpu) * 1e3


def _speed(world: World, repeats: int, rng: np.random.Generator) -> dict[str, Any]:
    q0, finger = world.joint_state()
    first = _timed(lambda: render_all(world, "raycast"))
    wall: dict[str, list[float]] = {r: [] for r in RENDERERS}
    cpu: dict[str, list[float]] = {r: [] for r in RENDERERS}
    for k in range(repeats):
        world.set_configuration(q0 + rng.normal(0.0, JOINT_JITTER, 7), finger)
        for renderer in RENDERERS if k % 2 == 0 else RENDERERS[::-1]:
            w, c = _timed_both(lambda r=renderer: render_all(world, r))
            wall[renderer].append(w)
            cpu[renderer].append(c)
    world.set_configuration(q0, finger)
    paired = [t / r for t, r in zip(wall["tiny"], wall["raycast"], strict=True)]
    tiny, ray = _stats(wall["tiny"]), _stats(wall["raycast"])
    return {
        "cameras": len(world.scene.cameras),
        "tiny": tiny,
        "raycast": ray,
        "tiny_cpu": _stats(cpu["tiny"]),
        "raycast_cpu": _stats(cpu["raycast"]),
        "raycast_first_capture_ms": first,
        "speedup_of_medians": tiny["median_ms"] / ray["median_ms"],
        "speedup_median_of_pairs": statistics.median(paired),
        "speedup_cpu_medians": statistics.median(cpu["tiny"]) / statistics.median(cpu["raycast"]),
    }


def _distances(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Nearest-neighbour distances (m) from each point of `a` to the cloud `b` (none from an
    empty `a`; infinite to an empty `b`)."""
    if len(a) == 0:
        return {"max": 0.0, "p99": 0.0, "mean": 0.0}
    if len(b) == 0:
        return {"max": float("inf"), "p99": float("inf"), "mean": float("inf")}
    d, _ = KDTree(b).query(a)
    return {"max": float(d.max()), "p99": float(np.percentile(d, 99)), "mean": float(d.mean())}


def _nearest_object(world: World, point: np.ndarray | None) -> str | None:
    if point is None:
        return None
    names = [o.name for o in world.scene.objects]
    if not names:
        return None
    distances = [np.linalg.norm(world.object_position(n) - point) for n in names]
    return names[int(np.argmin(distances))]


def _clouds(world: World, scene_name: str) -> dict[str, Any]:
    config = default_config(scene_name)
    bounds = Region(config.field.lower, config.field.upper)
    voxel = config.field.voxel_size
    seen = {r: perceive(world, bounds, voxel, world.scene.task.instruction, r) for r in RENDERERS}
    ray, tiny = seen["raycast"], seen["tiny"]
    forward, backward = _distances(ray.points, tiny.points), _distances(tiny.points, ray.points)
    hausdorff = max(forward["max"], backward["max"])
    # The same before down-sampling: every pixel's point, the robot taken out, no crop.
    raw = {r: scene_cloud(world, voxel_size=0.0, renderer=r).points for r in RENDERERS}
    raw_forward = _distances(raw["raycast"], raw["tiny"])
    raw_backward = _distances(raw["tiny"], raw["raycast"])
    targets = {
        r: {
            "centre": None if s.target is None else s.target.round(4).tolist(),
            "pixels": s.target_pixels,
            "nearest_object": _nearest_object(world, s.target),
        }
        for r, s in seen.items()
    }
    gap = None
    if ray.target is not None and tiny.target is not None:
        gap = float(np.linalg.norm(ray.target - tiny.target))
    same = targets["raycast"]["nearest_object"] == targets["tiny"]["nearest_object"]
    return {
        "voxel_size": voxel,
        "points": {"raycast": len(ray.points), "tiny": len(tiny.points)},
        "raycast_to_tiny_m": forward,
        "tiny_to_raycast_m": backward,
        "symmetric_max_m": hausdorff,
        "symmetric_p99_m": max(forward["p99"], backward["p99"]),
        "within_one_voxel": hausdorff <= voxel,
        "raw_points": {r: len(p) for r, p in raw.items()},
        "raw_symmetric_max_m": max(raw_forward["max"], raw_backward["max"]),
        "raw_symmetric_p99_m": max(raw_forward["p99"], raw_backward["p99"]),
        "instruction": world.scene.task.instruction,
        "task_target": world.scene.task.target,
        "target": targets,
        "target_centre_gap_m": gap,
        "same_target": bool(same and (ray.target is None) == (tiny.target is None)),
    }


def _replan(world: World, scene_name: str, policy, repeats: int) -> dict[str, Any]:
    config = condition_config(default_config(scene_name), "full")
    robot = robot_model(world.scene)
    planners = {
        "unguided": BasePlanner(policy, SamplerSettings(steps=config.sampler.steps)),  # as eval
        **{f"guided_{r}": GuidedPlanner(policy, config, renderer=r) for r in RENDERERS},
    }
    generator = torch.Generator().manual_seed(0)
    times: dict[str, list[float]] = {name: [] for name in planners}
    perception: dict[str, list[float]] = {name: [] for name in planners}

    def replan(name: str) -> None:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
        plan = planners[name].plan(world, context, decoder, generator)
        perception[name].append(plan.timings.get("perception", 0.0))

    for name in planners:  # warm-up: the ray caster's build, torch's caches
        replan(name)
    for _ in range(repeats):
        for name in planners:
            times[name].append(_timed(partial(replan, name)))
    medians = {name: statistics.median(t) for name, t in times.items()}
    return {
        **{name: _stats(t) for name, t in times.items()},
        "perception_median_ms": {n: statistics.median(p[1:]) for n, p in perception.items()},
        "guided_raycast_over_unguided": medians["guided_raycast"] / medians["unguided"],
        "guided_tiny_over_unguided": medians["guided_tiny"] / medians["unguided"],
    }


def run(repeats: int = 20, scenes: tuple[str, ...] = SCENES) -> dict[str, Any]:
    with torch_threads(1):  # as in eval's workers: one trial per core
        policy = load_policy()
        rng = np.random.default_rng(0)
        report: dict[str, Any] = {
            "repeats": repeats,
            "seed": 0,
            "machine": {
                "cpus": os.cpu_count(),
                "python": platform.python_version(),
                "processor": platform.processor() or platform.machine(),
            },
            "targets": {"speedup": SPEEDUP_TARGET, "replan_ratio": REPLAN_TARGET},
            "scenes": {},
        }
        for name in scenes:
            with World(load_named(name, seed=0)) as world:
                entry = {
                    "speed": _speed(world, repeats, rng),
                    "clouds": _clouds(world, name),
                    "replan": _replan(world, name, policy, max(3, repeats // 4)),
                    "ray_caster_parts": len(raycaster(world).parts),
                }
            report["scenes"][name] = entry
        return report


def print_report(report: dict[str, Any]) -> None:
    print(
        f"perception benchmark: ray caster vs TinyRenderer, seed {report['seed']}, "
        f"{report['repeats']} captures per renderer per scene ({report['machine']['cpus']} CPUs)"
    )
    header = (
        f"{'scene':21s} {'tiny ms':>8s} {'ray ms':>7s} {'speedup':>8s} {'(cpu)':>6s} {'first':>6s} "
        f"{'cloud max':>9s} {'p99':>6s} {'voxel':>6s} {'raw p99':>7s} {'target':>22s} "
        f"{'gap mm':>7s} "
        f"{'replan x':>9s} {'(tiny)':>7s}  re-plan ms: unguided / guided raycast (perception)"
        f" / guided tiny (perception)"
    )
    print(header)
    for name, r in report["scenes"].items():
        speed, clouds, replan = r["speed"], r["clouds"], r["replan"]
        target = clouds["target"]["raycast"]["nearest_object"] or "-"
        target += " =" if clouds["same_target"] else " DIFFERS"
        gap = clouds["target_centre_gap_m"]
        print(
            f"{name:21s} {speed['tiny']['median_ms']:8.1f} {speed['raycast']['median_ms']:7.1f} "
            f"{speed['speedup_of_medians']:7.1f}x {speed['speedup_cpu_medians']:5.1f}x "
            f"{speed['raycast_first_capture_ms']:6.0f} "
            f"{clouds['symmetric_max_m'] * 1e3:7.1f}mm {clouds['symmetric_p99_m'] * 1e3:4.1f}mm "
            f"{clouds['voxel_size'] * 1e3:4.0f}mm {clouds['raw_symmetric_p99_m'] * 1e3:5.2f}mm "
            f"{target:>22s} "
            f"{'-' if gap is None else f'{gap * 1e3:.1f}':>7s} "
            f"{replan['guided_raycast_over_unguided']:8.1f}x "
            f"{replan['guided_tiny_over_unguided']:6.1f}x  "
            f"{replan['unguided']['median_ms']:.0f} / {replan['guided_raycast']['median_ms']:.0f} "
            f"({replan['perception_median_ms']['guided_raycast']:.0f}) / "
            f"{replan['guided_tiny']['median_ms']:.0f} "
            f"({replan['perception_median_ms']['guided_tiny']:.0f})"
        )
    scenes = report["scenes"].values()
    worst = min(r["speed"]["speedup_of_medians"] for r in scenes)
    cloud = max(r["clouds"]["symmetric_max_m"] / r["clouds"]["voxel_size"] for r in scenes)
    replan = max(r["replan"]["guided_raycast_over_unguided"] for r in scenes)
    same = all(r["clouds"]["same_target"] for r in scenes)
    targets = report["targets"]
    replan_met = replan <= targets["replan_ratio"]
    print(
        f"slowest speedup {worst:.1f}x (target >= {targets['speedup']:.0f}x: "
        f"{'met' if worst >= targets['speedup'] else 'MISSED'}); "
        f"largest cloud distance {cloud:.2f} voxels ({'met' if cloud <= 1 else 'MISSED'}); "
        f"colour grounding {'the same target' if same else 'DIFFERS'} in every scene; "
        f"guided re-plan up to {replan:.1f}x an unguided one (target <= "
        f"{targets['replan_ratio']:.0f}x: {'met' if replan_met else 'MISSED'})"
    )


def main(json_path: str | None, repeats: int, overwrite: bool, scenes: str | None = None) -> int:
    chosen = SCENES if not scenes else tuple(s.strip() for s in scenes.split(",") if s.strip())
    return run_and_report(partial(run, repeats, chosen), print_report, json_path, overwrite)
