"""The conditions of the evaluation: how each re-plan turns perception into a chunk.

    base                 the base policy unguided
    init / denoise / full  initial-noise selection only, denoising guidance only, both
    semantic, collision, semantic+collision   `full` with only those terms of the config
    posthoc              base chunk, then the cuRobo-style optimisation (studio.eval.posthoc)
    demodiffusion        the retargeted wrist path, noised to an intermediate time and denoised

Every guided re-plan perceives afresh (studio.eval.perceive), rebuilds the distance field from the
cloud, puts the perceived target into the attractor and orientation terms, and the wrist path into
the demo term (its progress carried across re-plans).
"""

from __future__ import annotations

import time
from dataclasses import replace
from typing import Any

import numpy as np
import torch

from energies import SamplerSettings, sample
from energies.config import (
    AttractorTerm,
    DemoPathTerm,
    GuidanceConfig,
    OrientationTerm,
    TermConfig,
    build_field,
    build_guidance,
)
from energies.terms.demo_path import advance_progress
from studio.eval.demodiffusion import DemoDiffusion
from studio.eval.perceive import Perception, perceive
from studio.eval.posthoc import PosthocSettings, posthoc_optimise
from studio.perception.cloud import Region
from studio.policies.network import BasePolicy
from studio.rollout import BasePlanner, Plan, Planner, robot_model
from studio.world import World
from studio.wrist_path import WristPath

SEMANTIC = ("attractor", "orientation")
TERMS_OF = {
    "semantic": SEMANTIC,
    "collision": ("collision",),
    "semantic+collision": (*SEMANTIC, "collision"),
}
GUIDED = ("init", "denoise", "full", *TERMS_OF)
# The attractor guides the reach; once the fingers close near the target it lets go, else it would
# hold the hand down at the target's old place and forbid the lift.
HOLD_DISTANCE = 0.04  # metres from the grasp point to the perceived target
HOLD_OPENING = 0.03  # finger opening (m) below which the gripper is closing
CONDITIONS = ("base", *GUIDED, "posthoc", "demodiffusion")


def condition_config(config: GuidanceConfig, condition: str) -> GuidanceConfig:
    """The experiment's config as `condition` runs it: its sampler switches and its terms."""
    if condition not in GUIDED:
        raise ValueError(f"{condition!r} is not a guided condition; guided: {GUIDED}")
    switches = {
        "init": (True, False),
        "denoise": (False, True),
    }.get(condition, (True, True))
    sampler = replace(config.sampler, init_selection=switches[0], denoise_guidance=switches[1])
    terms = config.terms
    if condition in TERMS_OF:
        terms = tuple(t for t in terms if t.kind in TERMS_OF[condition])
    return replace(config, sampler=sampler, terms=terms)


def _bounds(config: GuidanceConfig) -> Region:
    return Region(config.field.lower, config.field.upper)


def _anchor(world: World, path: WristPath | None) -> np.ndarray | None:
    if path is None or path.anchor is None:
        return None
    return world.object_position(path.anchor)


def _replan_record(
    world: World, seen: Perception, field: Any, decoder: Any, result: Any
) -> dict[str, Any]:
    """What one guided re-plan saw and did: for tracing a failing episode."""
    with torch.no_grad():
        chunk = decoder(result.actions)
        clearance = (field(chunk.sphere_centres) - chunk.sphere_radii).amin(dim=-1)[0]
    return {
        "step": world.step_count,
        "ee": world.ee_pose()[0].round(4).tolist(),
        "target": None if seen.target is None else seen.target.round(4).tolist(),
        "cloud_points": len(seen.points),
        "energy": float(result.energy[0]),
        "term_energies": {k: float(v[0]) for k, v in result.term_energies.items()},
        "init_energies": None
        if result.init_energies is None
        else result.init_energies[0].round(decimals=3).tolist(),
        "step_gradient_norms": [
            float(s.action_gradient.flatten(1).norm(dim=-1)[0]) for s in result.trace
        ],
        "min_clearance_per_waypoint": clearance.round(decimals=4).tolist(),
        "planned_ee": chunk.ee_pos[0].round(decimals=3).tolist(),
    }


class GuidedPlanner:
    """init / denoise / full and the per-term variants."""

    def __init__(
        self, policy: BasePolicy, config: GuidanceConfig, path: WristPath | None = None
    ) -> None:
        self.policy, self.config, self.wrist = policy, config, path
        self.kinds = {t.kind for t in config.terms}
        self.progress = 0
        demo = [t for t in config.terms if isinstance(t, DemoPathTerm)]
        self.demo = demo[0] if demo else None
        self.window = demo[0].window if demo else None
        self.path: np.ndarray | None = None
        self.robot = None
        self.records: list[dict[str, Any]] | None = None  # per re-plan details when tracing

    def _terms(self, world: World, seen: Perception) -> tuple[TermConfig, ...]:
        terms: list[TermConfig] = []
        holding = False
        if seen.target is not None:
            grasp, _ = world.ee_pose()
            near = np.linalg.norm(grasp - seen.target) < HOLD_DISTANCE
            holding = bool(near and world.joint_state()[1] < HOLD_OPENING)
        for t in self.config.terms:
            if isinstance(t, (AttractorTerm, OrientationTerm)):
                if seen.target is None or holding:
                    continue  # nothing seen to attract to, or already holding it
                t = replace(t, target=tuple(float(v) for v in seen.target))
            elif isinstance(t, DemoPathTerm):
                if self.path is None:
                    continue
                t = replace(t, path=tuple(map(tuple, self.path.tolist())), progress=self.progress)
            terms.append(t)
        return tuple(terms)

    def plan(self, world, context, decoder, generator) -> Plan:
        if self.path is None:
            if self.wrist is not None:  # the task's recording, placed with its anchor
                self.path = self.wrist.placed(_anchor(world, self.wrist))
            elif self.demo is not None:  # else the config's own path, as it is
                self.path = np.array(self.demo.path, dtype=np.float64)
        semantic = bool(self.kinds & set(SEMANTIC))
        if semantic or "collision" in self.kinds:
            seen = perceive(
                world,
                _bounds(self.config),
                self.config.field.voxel_size,
                world.scene.task.instruction if semantic else None,
            )
        else:  # a demo path alone needs no camera
            seen = Perception(np.zeros((0, 3), np.float32), None)
        start = time.perf_counter()
        cloud = seen.points if "collision" in self.kinds and len(seen.points) else None
        field = build_field(self.config, cloud)
        field_ms = (time.perf_counter() - start) * 1e3
        guidance = build_guidance(replace(self.config, terms=self._terms(world, seen)), field)
        tracing = self.records is not None
        result = sample(
            self.policy,
            decoder,
            guidance,
            context,
            1,
            self.config.sampler,
            generator,
            trace=tracing,
        )
        timings = {**seen.timings, "field": field_ms, **result.timings}
        if self.records is not None:
            self.records.append(_replan_record(world, seen, field, decoder, result))
        return Plan(self.policy.to_robot(result.actions[0], context).numpy(), timings)

    def executed(self, world: World, actions: np.ndarray) -> None:
        if self.path is None or len(actions) == 0:
            return
        if self.robot is None:
            self.robot = robot_model(world.scene)
        ee = self.robot.forward(torch.as_tensor(actions[:, :7], dtype=torch.float32)).ee_pos
        path = torch.as_tensor(self.path, dtype=torch.float32)
        self.progress = advance_progress(path, ee, self.progress, self.window)


class PosthocPlanner:
    """The base chunk, its executed part optimised after sampling (studio.eval.posthoc)."""

    def __init__(
        self,
        policy: BasePolicy,
        config: GuidanceConfig,
        execute: int,
        settings: PosthocSettings | None = None,
    ) -> None:
        self.base = BasePlanner(policy)
        self.config, self.execute = config, execute
        self.settings = settings or PosthocSettings()
        self.semantic = any(t.kind in SEMANTIC for t in config.terms)

    def plan(self, world, context, decoder, generator) -> Plan:
        plan = self.base.plan(world, context, decoder, generator)
        instruction = world.scene.task.instruction if self.semantic else None
        seen = perceive(world, _bounds(self.config), self.config.field.voxel_size, instruction)
        start = time.perf_counter()
        field = build_field(self.config, seen.points if len(seen.points) else None)
        field_ms = (time.perf_counter() - start) * 1e3
        start = time.perf_counter()
        robot = decoder.robot
        q_now = torch.as_tensor(world.joint_state()[0], dtype=torch.float32)
        head = torch.as_tensor(plan.actions[: self.execute, :7], dtype=torch.float32)
        goal = None if seen.target is None else torch.as_tensor(seen.target, dtype=torch.float32)
        q, _ = posthoc_optimise(robot, field, q_now, head, goal, self.settings, generator)
        actions = plan.actions.copy()
        actions[: self.execute, :7] = q.numpy()
        timings = {
            **plan.timings,
            **seen.timings,
            "field": field_ms,
            "posthoc": (time.perf_counter() - start) * 1e3,
        }
        return Plan(actions, timings)

    def executed(self, world: World, actions: np.ndarray) -> None:
        pass


def make_planner(
    condition: str,
    policy: BasePolicy,
    config: GuidanceConfig,
    path: WristPath | None,
    execute: int,
) -> Planner:
    if condition == "base":
        return BasePlanner(policy, SamplerSettings(steps=config.sampler.steps))
    if condition == "posthoc":
        return PosthocPlanner(policy, config, execute)
    if condition == "demodiffusion":
        if path is None:
            raise ValueError("demodiffusion needs a wrist path (the experiment's recording)")
        return DemoDiffusion(policy, path, config.sampler.steps)
    if condition not in GUIDED:
        raise ValueError(f"unknown condition {condition!r}; conditions are {CONDITIONS}")
    return GuidedPlanner(policy, condition_config(config, condition), path)
