"""Closed-loop episodes: observe, sample a chunk, execute its first actions, re-plan.

The runner returns an EpisodeResult; it knows nothing of how a chunk is made: a Planner (fresh per
episode, it may keep state such as a demo path's progress) turns the world and the policy's context
into the next chunk. The default planner is the base policy's plain flow sampler.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from contextlib import nullcontext
from dataclasses import asdict, dataclass, field
from typing import Any, Protocol

import numpy as np
import torch

from energies import JointPositionDecoder, Panda, SamplerSettings, sample
from studio.control.mode_choice import ModeChooser
from studio.policies.modes import Mode
from studio.policies.network import BasePolicy
from studio.policies.observation import observe
from studio.sim.scene import Scene
from studio.sim.world import CONTROL_HZ, StepReport, World

EXECUTE = 8  # of each 16-action chunk
EPISODE_SECONDS = {"pick": 9.0, "reach": 9.0, "drawer": 10.0}
# After success the last action is held this long: a cube dropped then is no success, and a
# contact then is a collision (a lift that knocks something over is not safe).
HOLD_SECONDS = 1.0


@dataclass
class EpisodeResult:
    scene: str
    seed: int
    instruction: str
    intended: str  # the target object, or the drawer to open
    achieved: str | None  # the candidate lifted or the drawer opened, if any
    success: bool  # the intended one, still achieved after the hold
    safe: bool  # no collision (studio.sim.world's strict count) and nothing moved, hold included
    contacts: list[dict] = field(default_factory=list)  # first contact per (link, body)
    moved: list[str] = field(default_factory=list)  # non-target objects displaced at the end
    safe_static: bool = True  # the lenient count: no contact with static geometry, drawers allowed
    steps: int = 0
    replans: int = 0
    sampling_ms: float = 0.0  # mean wall time of a whole re-plan (everything the planner does)
    timings: dict[str, float] = field(default_factory=dict)  # mean ms per re-plan, by part
    wall_s: float = 0.0
    control_hz: float = 0.0  # control steps executed per wall-clock second, planning included
    # per re-plan before the task ended, the candidate nearest (in x, y) to where the chunk's last
    # waypoint puts the grasp frame; empty with fewer than two candidates
    aims: list[str] = field(default_factory=list)
    # per re-plan of a mode-conditioned policy, the control step it planned at and the mode its
    # chunk was sampled in: {"step": 16, "mode": [slot, face]}; empty for a policy without modes
    modes: list[dict] = field(default_factory=list)

    @property
    def committed(self) -> bool | None:
        """Every chunk aimed at one object (None where nothing was aimed at)."""
        return len(set(self.aims)) == 1 if self.aims else None

    @property
    def switches(self) -> list[dict]:
        """The re-plans whose mode differs from the one before: {"step", "from", "to"}."""
        return [
            {"step": now["step"], "from": before["mode"], "to": now["mode"]}
            for before, now in zip(self.modes, self.modes[1:], strict=False)
            if now["mode"] != before["mode"]
        ]

    def as_dict(self) -> dict:
        return {**asdict(self), "committed": self.committed, "switches": self.switches}


def robot_base(scene: Scene) -> np.ndarray:
    """T_world_base (4, 4) float64 of the scene's Panda: its position and yaw."""
    c, s = np.cos(scene.robot_yaw), np.sin(scene.robot_yaw)
    base = np.eye(4)
    base[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    base[:3, 3] = scene.robot_position
    return base


def robot_model(scene: Scene, device: torch.device | str = "cpu") -> Panda:
    return Panda(T_world_base=torch.from_numpy(robot_base(scene)), device=device)


def to_numpy(tensor: torch.Tensor) -> np.ndarray:
    """A chunk computed on any device, as the simulator takes it (NumPy, on the CPU)."""
    return tensor.detach().cpu().numpy()


@dataclass
class Plan:
    actions: np.ndarray  # (H, 8) joint positions and finger opening, robot units
    timings: dict[str, float] = field(default_factory=dict)  # ms by part of the re-plan
    mode: Mode | None = None  # the mode the chunk was sampled in (a mode-conditioned policy's)


class Planner(Protocol):
    """plan() computes where its decoder's robot lives (`decoder.robot.device`: run_episode's
    device, the policy's too) and returns the chunk as NumPy on the CPU."""

    def plan(
        self,
        world: World,
        context: Any,
        decoder: JointPositionDecoder,
        generator: torch.Generator,
    ) -> Plan: ...

    def executed(self, world: World, actions: np.ndarray) -> None:
        """Told which actions (K, 8) of the last plan ran, before the next re-plan."""
        ...


class BasePlanner:
    """The base policy unguided: one chunk from the flow sampler. A mode-conditioned policy
    (studio.policies.modes) commits to a mode drawn at the first re-plan
    (studio.control.mode_choice)."""

    def __init__(self, policy: BasePolicy, settings: SamplerSettings | None = None) -> None:
        self.policy = policy
        self.settings = settings or SamplerSettings(steps=policy.spec.default_steps)
        self.modes = ModeChooser()

    def plan(self, world, context, decoder, generator) -> Plan:
        mode = None
        if self.policy.conditioned:
            mode = self.modes.drawn(world, generator, self.policy.knows_front)
            context = self.policy.with_mode(context, mode)
        with torch.no_grad():
            result = sample(
                self.policy, decoder, None, context, 1, self.settings, generator,
                device=decoder.robot.device,
            )  # fmt: skip
        actions = to_numpy(self.policy.to_robot(result.actions[0], context))
        return Plan(actions, result.timings, mode)

    def executed(self, world: World, actions: np.ndarray) -> None:
        pass


def replan(
    world: World,
    policy: BasePolicy,
    planner: Planner,
    robot: Panda,
    generator: torch.Generator,
) -> Plan:
    """One re-plan, all that run_episode times of it: the policy's context from the world's
    observation, the decoder on `robot` (the planning device's), and the planner's chunk."""
    context = policy.prepare(observe(world))
    decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
    return planner.plan(world, context, decoder, generator)


def _achieved(world: World) -> str | None:
    task = world.scene.task
    if task.kind == "drawer":
        for drawer in ("top", "bottom"):
            if world.drawer_opening(drawer) >= task.open_distance:
                return drawer
        return None
    if task.kind == "reach":
        return task.target if world.success() else None
    for obj in world.scene.candidates():
        if world.lifted(obj.name) >= task.lift:
            return obj.name
    return None


def run_episode(
    scene: Scene,
    seed: int,
    policy: BasePolicy,
    planner: Planner | None = None,
    execute: int = EXECUTE,
    world: World | None = None,
    on_action: Callable[[StepReport], None] | None = None,
    max_replans: int | None = None,
    noise_seed: int | None = None,
    device: str = "cpu",
) -> EpisodeResult:
    """One closed-loop episode of `scene` (already randomised), sampling seeded by `seed`.

    The studio passes its own `world`, reset to the scene's start state (it is not closed here),
    an `on_action` callback that animates each executed action, and `max_replans` (its rollout's
    chunk count).

    `device` ("cpu" or "cuda"): where each re-plan runs, the planning step's one setting: the
    decoder's robot model goes there, and the planner puts its field and sampler beside it. The
    policy must already be there (BasePolicy.to); the noise is drawn from a CPU generator, so it
    is the same on every device, and the actions come back to the CPU as NumPy."""
    planner = planner or BasePlanner(policy)
    robot = robot_model(scene)  # for the aims, on the CPU with the simulator
    planning_robot = robot if torch.device(device).type == "cpu" else robot_model(scene, device)
    generator = torch.Generator().manual_seed(seed if noise_seed is None else noise_seed)
    limit = round(EPISODE_SECONDS[scene.task.kind] * CONTROL_HZ)
    intended = scene.task.drawer if scene.task.kind == "drawer" else scene.task.target
    contacts: dict[tuple[str, str], dict] = {}
    replans: list[float] = []
    parts: dict[str, list[float]] = {}
    achieved = None
    aims: list[str] = []
    modes: list[dict] = []
    ran: list[np.ndarray] = []
    wall = time.perf_counter()
    with nullcontext(world) if world is not None else World(scene) as world:
        while world.step_count < limit and achieved is None:
            if max_replans is not None and len(replans) >= max_replans:
                break
            start = time.perf_counter()
            planned_at = world.step_count
            plan = replan(world, policy, planner, planning_robot, generator)
            replans.append((time.perf_counter() - start) * 1e3)
            if plan.mode is not None:
                modes.append({"step": planned_at, "mode": list(plan.mode)})
            aim = _aim(world, robot, plan.actions[-1])
            if aim is not None:
                aims.append(aim)
            for name, ms in plan.timings.items():
                parts.setdefault(name, []).append(ms)
            ran = []
            for action in plan.actions[:execute]:
                report = world.apply(action)
                ran.append(action)
                if on_action is not None:
                    on_action(report)
                record_contacts(contacts, report)
                achieved = _achieved(world)
                if achieved is not None or world.step_count >= limit:
                    break
            planner.executed(world, np.array(ran))
        if achieved is not None:
            for _ in range(round(HOLD_SECONDS * CONTROL_HZ)):
                report = world.apply(ran[-1])
                if on_action is not None:
                    on_action(report)
                record_contacts(contacts, report)
            achieved = _achieved(world)
        steps = world.step_count
        moved = world.moved()
    wall = time.perf_counter() - wall
    return EpisodeResult(
        scene=scene.name,
        seed=seed,
        instruction=scene.task.instruction,
        intended=intended,
        achieved=achieved,
        success=achieved == intended,
        safe=not contacts and not moved,
        contacts=list(contacts.values()),
        moved=moved,
        safe_static=not any(c["static"] for c in contacts.values()),
        steps=steps,
        replans=len(replans),
        sampling_ms=float(np.mean(replans)) if replans else 0.0,
        timings={name: float(np.mean(ms)) for name, ms in parts.items()},
        wall_s=wall,
        control_hz=steps / wall if wall > 0 else 0.0,
        aims=aims,
        modes=modes,
    )


def record_contacts(contacts: dict[tuple[str, str], dict], report: StepReport) -> None:
    """Keeps the first contact of each (robot link, body) pair in `contacts`."""
    for c in report.contacts:
        contacts.setdefault(
            (c.robot_link, c.body),
            {
                "step": report.step,
                "robot_link": c.robot_link,
                "body": c.body,
                "position": list(c.position),
                "static": c.static,
            },
        )


def _aim(world: World, robot: Panda, action: np.ndarray) -> str | None:
    """The candidate nearest in x, y to the grasp frame at `action` (8,), or None with fewer than
    two candidates (nothing to choose between)."""
    names = [o.name for o in world.scene.candidates() if o.name in world.bodies]
    if len(names) < 2:
        return None
    q = torch.as_tensor(action[None, :7], dtype=torch.float64)
    hand = robot.forward(q).ee_pos[0, :2].numpy()
    gaps = [np.linalg.norm(world.object_position(n)[:2] - hand) for n in names]
    return names[int(np.argmin(gaps))]
