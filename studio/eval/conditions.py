"""The conditions of the evaluation: how each re-plan turns perception into a chunk.

    base                 the base policy unguided
    init / denoise / full  initial-noise selection only, denoising guidance only, both
    lookahead            `full` with the noise look-ahead (studio.control.noise_choice)
    semantic, collision, semantic+collision   `full` with only those terms of the config
    posthoc              base chunk, then the cuRobo-style optimisation (studio.eval.posthoc)
    demodiffusion        the retargeted wrist path, noised to an intermediate time and denoised

The guided conditions are settings of the one closed-loop planner,
studio.control.planner.GuidedPlanner (perception, neutral points, field, freeze zone, sampling),
which the studio's rollout runs too.
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import torch

from energies import Panda, SamplerSettings
from energies.config import GuidanceConfig
from energies.field_cache import FieldCache
from studio.control.mode_choice import LOOKAHEAD
from studio.control.planner import SEMANTIC, GuidedPlanner
from studio.control.rollout import BasePlanner, Plan, Planner, robot_model
from studio.eval.condition_names import CONDITIONS, GUIDED, TERMED
from studio.eval.demodiffusion import DemoDiffusion
from studio.eval.posthoc import PosthocSettings, posthoc_optimise
from studio.perception.cloud import Region
from studio.perception.perceive import perceive
from studio.policies.network import BasePolicy
from studio.sim.world import World
from studio.wrist.path import WristPath

# the term kinds each of TERMED keeps
TERMS_OF = dict(
    zip(
        TERMED,
        (SEMANTIC, ("collision", "support"), (*SEMANTIC, "collision", "support")),
        strict=True,
    )
)


def condition_config(config: GuidanceConfig, condition: str) -> GuidanceConfig:
    """The experiment's config as `condition` runs it: its sampler switches and its terms."""
    if condition not in GUIDED:
        raise ValueError(f"{condition!r} is not a guided condition; guided: {GUIDED}")
    switches = {
        "init": (True, False),
        "denoise": (False, True),
    }.get(condition, (True, True))
    sampler = replace(config.sampler, init_selection=switches[0], denoise_guidance=switches[1])
    if condition == "lookahead":
        sampler = replace(sampler, init_lookahead=True)
    terms = config.terms
    if condition in TERMS_OF:
        terms = tuple(t for t in terms if t.kind in TERMS_OF[condition])
    return replace(config, sampler=sampler, terms=terms)


def _bounds(config: GuidanceConfig) -> Region:
    return Region(config.field.lower, config.field.upper)


class PosthocPlanner:
    """The base chunk, its executed part optimised after sampling (studio.eval.posthoc).

    The base chunk is sampled on run_episode's device; the optimisation runs on the CPU."""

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
        self.fields = FieldCache()  # rebuilt only when the cloud's occupancy changed
        self.cpu_robot: Panda | None = None  # the optimisation's robot beside a CUDA policy

    def plan(self, world, context, decoder, generator) -> Plan:
        plan = self.base.plan(world, context, decoder, generator)
        instruction = world.scene.task.instruction if self.semantic else None
        seen = perceive(world, _bounds(self.config), self.config.field.voxel_size, instruction)
        start = time.perf_counter()
        field = self.fields.build(self.config, seen.points if len(seen.points) else None)
        field_ms = (time.perf_counter() - start) * 1e3
        start = time.perf_counter()
        robot = decoder.robot
        if robot.device.type != "cpu":
            if self.cpu_robot is None:
                self.cpu_robot = robot_model(world.scene)
            robot = self.cpu_robot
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
        return Plan(actions, timings, plan.mode)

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
    # a mode-conditioned policy imagines its look-ahead executing what eval executes
    lookahead = replace(LOOKAHEAD, execute=min(max(execute, 2), policy.spec.horizon))
    return GuidedPlanner(policy, condition_config(config, condition), path, lookahead=lookahead)
