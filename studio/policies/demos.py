"""Demonstration data: scripted episodes in obstacle-free scenes, turned into training chunks."""

from __future__ import annotations

import random
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import torch

from studio.policies.modes import FRONT
from studio.policies.observation import observe
from studio.sim.expert import (
    GRASP_FACES,
    YAW_FACES,
    Demonstration,
    InverseKinematics,
    demonstrate,
    draw_style,
)
from studio.sim.scene import Scene, load_named
from studio.sim.world import World
from studio.workers import one_thread_pool

# Obstacle-free skills: a single cube, several candidates (the expert picks one at random),
# and the cabinet (the expert opens either drawer at random).
DEFAULT_MIX = {"single_pick": 300, "multi_choice": 300, "drawer": 240}
# A mix entry "reach:NAME" is scene NAME with its task made a reach of the same target (the
# hand held at the cube, tolerance 3 cm), every episode from the front (studio.sim.expert's "front"
# approach, a target under a board's); the top-down approach is the picks'.
REACH_PREFIX = "reach:"
REACH_MIX = REACH_PREFIX + "single_pick"  # `omniguide train --reach N` adds N of these
# The cube on a platform, in a pen, beside posts or under a board: `omniguide train --support N`
# adds N of these. A scene family's demonstrations draw their layouts from seeds no evaluation
# uses (reported 0-99, calibration 1000-9999), so no layout a policy is scored on is trained on.
SUPPORT_MIX = "family_support"
FAMILY_DEMO_SEEDS = 90_000
HORIZON = 16


@dataclass
class ChunkDataset:
    observations: np.ndarray  # (N, O)
    chunks: np.ndarray  # (N, H, 8) absolute joint targets and finger openings
    episodes: int
    failed: int
    # (N, 2) each chunk's episode mode: the choice's slot (candidate index, or drawer top 0 /
    # bottom 1) and the grasp face's index in YAW_FACES (FRONT for a reach from the front);
    # None for data made before modes
    modes: np.ndarray | None = None


START_JITTER = 0.15  # rad: demonstrations start near, not at, the scene's start pose
PERTURBATION = 0.05  # rad: smooth offsets on the executed joint targets (see demonstrate)


Job = tuple[str, int] | tuple[str, int, bool] | tuple[str, int, bool, str]


def _one(job: Job) -> Demonstration:
    """One demonstration from a start pose jittered per joint, so the data covers recoveries.
    With a third element True the episode's approach style is drawn (studio.sim.expert.draw_style)
    after the jitter, its grasp face among GRASP_FACES[fourth element] ("all" when absent);
    without it the draws are the shipped checkpoint's."""
    name, seed = job[0], job[1]
    styled = len(job) > 2 and bool(job[2])
    faces = GRASP_FACES[job[3] if len(job) > 3 else "all"]
    ik = _worker_ik()
    rng = random.Random(seed)
    with World(demo_scene(name, seed)) as world:
        start = np.asarray(world.scene.start_q) + [
            rng.uniform(-1, 1) * START_JITTER for _ in range(7)
        ]
        world.set_configuration(start, world.scene.start_gripper)
        perturbation = PERTURBATION if seed % 2 else 0.0  # half the episodes perturbed
        # A reach demonstration always comes in from the front: its top-down approach would be
        # a pick's (the same observation, the same mode) without the close and lift.
        front = name.startswith(REACH_PREFIX)
        style = draw_style(rng, world.scene.task, front, faces) if styled else None
        try:
            demo = demonstrate(world, rng, ik, observe, perturbation, style=style)
        except ValueError:  # no IK solution for a pose of the drawn style: the episode fails
            if style is None:
                raise
            empty = np.zeros((0, 8))
            demo = Demonstration(world.scene.name, seed, "", empty, empty, False)
    demo.seed = seed
    return demo


def demo_scene(name: str, seed: int) -> Scene:
    """The shipped scene `name` drawn with `seed`; for "reach:NAME" with its task a reach."""
    if not name.startswith(REACH_PREFIX):
        return load_named(name, seed)
    scene = load_named(name.removeprefix(REACH_PREFIX), seed)
    if scene.task.kind != "pick":
        raise ValueError(f"{name}: a reach is made from a pick scene, not a {scene.task.kind}")
    reach = replace(scene.task, kind="reach", instruction="reach the {colour} cube")
    return replace(scene, task=reach)


def episode_seeds(name: str, count: int, seed: int = 0) -> range:
    """The seeds of mix entry `name`'s `count` episodes: seed * 100000 + k, from
    FAMILY_DEMO_SEEDS on for a scene family."""
    family = load_named(name.removeprefix(REACH_PREFIX)).generator is not None
    first = seed * 100_000 + (FAMILY_DEMO_SEEDS if family else 0)
    return range(first, first + count)


_IK: InverseKinematics | None = None


def _worker_ik() -> InverseKinematics:
    global _IK
    if _IK is None:
        torch.set_num_threads(1)  # one process per core already
        _IK = InverseKinematics()
    return _IK


def chunks_of(demo: Demonstration, horizon: int = HORIZON) -> tuple[np.ndarray, np.ndarray]:
    """Every step's observation with the next `horizon` actions, the last one repeated past the end
    (so the policy learns to hold the final pose)."""
    actions = demo.actions
    padded = np.concatenate([actions, np.repeat(actions[-1:], horizon, axis=0)])
    windows = np.stack([padded[t : t + horizon] for t in range(len(actions))])
    return demo.observations, windows


def generate(
    mix: dict[str, int] = DEFAULT_MIX,
    seed: int = 0,
    workers: int = 2,
    progress: Callable[[int, int], object] | None = None,
    styles: bool = False,
    grasp_faces: str = "all",
) -> ChunkDataset:
    """Runs the demonstrator `mix[name]` times per scene (seed * 100000 + k); keeps successes.

    `styles` (default off, so the defaults still make the shipped checkpoint's data): each
    episode draws an approach style (studio.sim.expert.draw_style: transit height, via point, speed,
    hover, grasp face, drawer), the breadth a population of teleoperators would show;
    `grasp_faces` ("all" or "nearest", studio.sim.expert.GRASP_FACES) the faces it may grasp."""
    if grasp_faces not in GRASP_FACES:
        raise ValueError(f"grasp_faces must be one of {sorted(GRASP_FACES)}, got {grasp_faces!r}")
    jobs: list[tuple[str, int, bool, str]] = [
        (name, episode_seed, styles, grasp_faces)
        for name, count in mix.items()
        for episode_seed in episode_seeds(name, count, seed)
    ]
    observations, chunks, modes, failed = [], [], [], 0
    # Each worker builds its own PyBullet clients.
    with one_thread_pool(workers) if workers > 1 else _Serial() as pool:
        for done, demo in enumerate(pool.imap(_one, jobs, chunksize=4), start=1):
            if demo.success:
                obs, windows = chunks_of(demo)
                observations.append(obs)
                chunks.append(windows)
                face = FRONT if demo.front else YAW_FACES.index(demo.face)
                modes.append(np.tile([demo.slot, face], (len(obs), 1)))
            else:
                failed += 1
            if progress is not None:
                progress(done, len(jobs))
    return ChunkDataset(
        np.concatenate(observations),
        np.concatenate(chunks),
        len(jobs) - failed,
        failed,
        np.concatenate(modes),
    )


class _Serial:
    def imap(self, fn, jobs, chunksize=1):  # noqa: ARG002
        return map(fn, jobs)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False
