"""`omniguide bench solvability`: can a careful scripted expert do each clutter scene safely?

For every clutter-type scene and seed, the obstacle-aware expert (studio.sim.expert.
obstacle_aware_style: transit above the tallest obstacle, then a vertical descent; a front
approach under a board) runs in PyBullet. A seed counts as solved when the task succeeds and
every Panda collision sphere (energies.robot.Panda, placed by the scene's robot base) stays at
least CLEARANCE from every obstacle and furniture body at every executed control step (and at
three states interpolated between steps). Distances are exact: an upright cylinder's and a yawed
box's distance to a point, minus the sphere radius. A dynamic obstacle counts from the step at
which it appears.
"""

from __future__ import annotations

import random
import time
from functools import partial
from typing import Any

import numpy as np
import torch

from energies.robot import Panda
from studio.bench import run_and_report
from studio.control.rollout import robot_base
from studio.sim.expert import (
    InverseKinematics,
    demonstrate,
    distance_to,
    obstacle_aware_style,
    obstacle_poses,
)
from studio.sim.scene import Scene, SceneObject, load_named
from studio.sim.world import World

SCENES = ("clutter_pick", "shelf_reach", "clutter_multi_choice", "dynamic")
CLEARANCE = 0.03  # m
BETWEEN = 4  # states per control step checked (the step's own and three interpolated)


def clearances(scene: Scene, q: np.ndarray, robot: Panda) -> dict[str, float]:
    """Smallest sphere-surface distance (m) to each obstacle over joint states q (T, 7), T at the
    control rate from step 1; a dynamic obstacle from its appearing step on."""
    fine = [q[:1]]
    for a, b in zip(q[:-1], q[1:], strict=True):
        fine.append(a + (b - a) * (np.arange(1, BETWEEN + 1)[:, None] / BETWEEN))
    states = np.concatenate(fine)
    steps = np.concatenate([[1], np.repeat(np.arange(2, len(q) + 1), BETWEEN)])
    spheres = robot.forward(torch.as_tensor(states, dtype=torch.float64)).sphere_centres.numpy()
    radii = robot.sphere_radii.numpy()
    found = {}
    for obj, position in obstacle_poses(scene):
        if supports(obj, position, scene):
            continue  # what the target stands on is kept clear of as little as the table is
        keep = np.ones(len(states), bool)
        if scene.dynamic is not None and scene.dynamic.object == obj.name:
            keep = steps > scene.dynamic.appear_at_step
        points = spheres[keep].reshape(-1, 3)
        gap = distance_to(obj, position, points).reshape(int(keep.sum()), -1) - radii
        found[obj.name] = float(gap.min())
    return found


def supports(obj: SceneObject, position: tuple[float, float, float], scene: Scene) -> bool:
    """Whether the target stands on `obj` (a box whose top meets the target's bottom, under its
    centre): a grasp's fingertips come down to that top, so it is a support like the table,
    not an obstacle to keep CLEARANCE from. Touching it is still a collision."""
    target = scene.target
    if obj.shape != "box" or target.shape != "box":
        return False
    top = position[2] + obj.size[2] / 2
    under = np.all(
        np.abs(np.subtract(target.position[:2], position[:2])) <= np.asarray(obj.size[:2]) / 2
    )
    return bool(under and abs(top - (target.position[2] - target.size[2] / 2)) < 1e-3)


_IK: InverseKinematics | None = None


def expert_episode(scene_name: str, seed: int) -> dict[str, Any]:
    """One obstacle-aware expert episode: success, the smallest clearance per obstacle, solved."""
    return {"scene": scene_name, "seed": seed, **expert_check(load_named(scene_name, seed), seed)}


def expert_check(scene: Scene, seed: int) -> dict[str, Any]:
    """The obstacle-aware expert on `scene` (already laid out), its style drawn with `seed`:
    success, the smallest clearance per obstacle, and whether that solves it."""
    global _IK
    if _IK is None:
        _IK = InverseKinematics()
    ik = _IK if not np.any(scene.robot_position) and scene.robot_yaw == 0 else None
    ik = ik or InverseKinematics(robot_base(scene))
    joints: list[np.ndarray] = []
    with World(scene) as world:
        style = obstacle_aware_style(world, scene.task.target, ik)
        apply = world.apply

        def recorded(action: np.ndarray):
            report = apply(action)
            joints.append(report.q)
            return report

        world.apply = recorded  # type: ignore[method-assign]
        demo = demonstrate(
            world, random.Random(seed), ik, lambda _: 0.0, style=style, choice=scene.task.target
        )
    gaps = clearances(scene, np.array(joints), ik.robot)
    least = min(gaps.values(), default=None)  # None: nothing to keep clear of
    return {
        "success": demo.success,
        "clearance": least,
        "clearances": gaps,
        "solved": bool(demo.success and (least is None or least >= CLEARANCE)),
    }


def run(seeds: range, scenes: tuple[str, ...] = SCENES) -> dict[str, Any]:
    torch.set_num_threads(1)
    start = time.perf_counter()
    report: dict[str, Any] = {
        "seeds": [seeds.start, seeds.stop - 1],
        "clearance": CLEARANCE,
        "scenes": {},
    }
    for name in scenes:
        episodes = [expert_episode(name, seed) for seed in seeds]
        solved = sum(e["solved"] for e in episodes)
        report["scenes"][name] = {
            "solved_rate": solved / len(episodes),
            "solved": solved,
            "success_rate": sum(e["success"] for e in episodes) / len(episodes),
            "min_clearance": min(
                (e["clearance"] for e in episodes if e["clearance"] is not None), default=None
            ),
            "episodes": episodes,
        }
    report["seconds"] = time.perf_counter() - start
    return report


def print_report(report: dict[str, Any]) -> None:
    lo, hi = report["seeds"]
    print(
        f"obstacle-aware expert, seeds {lo}-{hi}, solved = success with every collision sphere "
        f">= {report['clearance'] * 100:.0f} cm from every obstacle ({report['seconds']:.0f} s)"
    )
    print(f"{'scene':22s} {'solved':>8s} {'success':>8s} {'min clearance':>14s}")
    for name, r in report["scenes"].items():
        least = r["min_clearance"]
        shown = "no obstacle" if least is None else f"{least * 100:11.1f} cm"
        print(f"{name:22s} {r['solved_rate']:8.0%} {r['success_rate']:8.0%} {shown:>14s}")


def parse_seeds(text: str) -> range:
    """'0-99' or '7' -> a range of seeds."""
    lo, _, hi = text.partition("-")
    return range(int(lo), int(hi or lo) + 1)


def main(seeds: str, json_path: str | None, overwrite: bool) -> int:
    return run_and_report(partial(run, parse_seeds(seeds)), print_report, json_path, overwrite)
