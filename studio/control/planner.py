"""The closed-loop guided planning step, in one place: eval, the studio and the benchmarks call it.

Per re-plan: perceive (the scene's cameras: obstacle cloud and the instruction's target), take the
neutral points out of the cloud (around the hand and the target), build the field, fill the
perceived target into the attractor and orientation terms and the wrist path into the demo term,
check the freeze zone, sample, and return the chunk in robot units. Between re-plans it is told
what ran, to advance the demo path's progress. A mode-conditioned policy's mode comes from the
mode look-ahead (studio.control.mode_choice); with the sampler's `init_lookahead`, an unconditioned
policy's initial noise from the noise look-ahead (studio.control.noise_choice), where its
observation can be imagined (else the sampler scores each candidate's chunk alone).

What comes from ground truth: the policy's own inputs, the table height for the support term,
and the anchor object that places a recorded wrist path (the cabinet).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import torch

from energies import sample
from energies.config import GuidanceConfig, TermConfig, build_guidance
from energies.field_cache import FieldCache
from energies.guidance import Guidance
from energies.terms import registry
from energies.terms.demo_path import Alignment, advance_progress
from energies.zones import FreezeZone, box_distance, neutral_mask
from studio.control.imagination import imaginable
from studio.control.mode_choice import LOOKAHEAD, LookaheadSettings, ModeChooser, committed
from studio.control.noise_choice import noise_lookahead
from studio.control.rollout import BasePlanner, Plan, robot_model, to_numpy
from studio.perception.cloud import Region
from studio.perception.perceive import Perception, perceive
from studio.perception.rendering import DEFAULT_RENDERER, Renderer
from studio.policies.modes import Mode
from studio.policies.network import BasePolicy
from studio.sim.world import World
from studio.wrist.path import WristPath

# The built-in kinds that need the perceived target (energies.terms.registry: reads "target").
SEMANTIC = registry.reading("target")
# The attractor guides the reach; once the fingers close near the target it lets go, else it would
# hold the hand down at the target's old place and forbid the lift.
HOLD_DISTANCE = 0.04  # metres from the grasp point to the perceived target
HOLD_OPENING = 0.03  # finger opening (m) below which the gripper is closing


def table_top(world: World) -> float:
    return float(world.scene.table_centre[2] + world.scene.table_size[2] / 2.0)


def _anchor(world: World, path: WristPath | None) -> np.ndarray | None:
    if path is None or path.anchor is None:
        return None
    return world.object_position(path.anchor)


def _replan_record(
    world: World, seen: Perception, field: Any, decoder: Any, result: Any, frozen: bool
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
        "frozen": frozen,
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


@dataclass(frozen=True)
class _Setting:
    """What one re-plan guides with: the field, the guidance, and the look-ahead's judge."""

    field: Any
    guidance: Guidance
    judge: Callable[[LookaheadSettings], Guidance]
    field_ms: float
    occupied: np.ndarray | None  # the obstacle cloud's voxels (None: no obstacle seen)


class GuidedPlanner:
    """A guidance config run closed loop (eval's init / denoise / full, the studio's rollout)."""

    def __init__(
        self,
        policy: BasePolicy,
        config: GuidanceConfig,
        path: WristPath | None = None,
        renderer: Renderer = DEFAULT_RENDERER,
        lookahead: LookaheadSettings | None = LOOKAHEAD,
    ) -> None:
        self.policy, self.config, self.wrist = policy, config, path
        self.renderer: Renderer = renderer  # of the scene's cameras (studio.perception.rendering)
        # What each kind needs filled in, read from the registry (a kind registered later too).
        reads = {t.kind: registry.kind_of(t).reads for t in config.terms}
        self.needs = {need for kind_reads in reads.values() for need in kind_reads}
        self.progress = 0
        demo = [t for t in config.terms if "wrist_path" in reads[t.kind]]
        self.demo: Any = demo[0] if demo else None
        self.path: np.ndarray | None = None
        self.robot = None
        self.freeze = None if config.freeze is None else FreezeZone(**vars(config.freeze))
        self.base = BasePlanner(policy, replace(config.sampler, init_selection=False))
        # A mode-conditioned policy's mode: chosen by the look-ahead's guidance energy (None: drawn
        # as unguided); the frozen re-plans keep it.
        self.lookahead = lookahead
        self.modes = self.base.modes = ModeChooser(committed(lookahead or LOOKAHEAD, policy))
        self.records: list[dict[str, Any]] | None = None  # per re-plan details when tracing
        # The field is rebuilt only when the obstacle cloud's occupancy changed (static scenes).
        self.fields = FieldCache()

    def _terms(self, world: World, seen: Perception) -> tuple[TermConfig, ...]:
        terms: list[TermConfig] = []
        holding = False
        if seen.target is not None:
            grasp, _ = world.ee_pose()
            near = np.linalg.norm(grasp - seen.target) < HOLD_DISTANCE
            holding = bool(near and world.joint_state()[1] < HOLD_OPENING)
        for t in self.config.terms:
            reads = registry.kind_of(t).reads
            if "target" in reads:
                if seen.target is None or holding:
                    continue  # nothing seen to attract to, or already holding it
                t = replace(t, target=tuple(float(v) for v in seen.target))
            if "wrist_path" in reads:
                if self.path is None:
                    continue
                t = replace(t, path=tuple(map(tuple, self.path.tolist())), progress=self.progress)
            terms.append(t)
        return tuple(terms)

    def _perceive(self, world: World) -> Perception:
        semantic = "target" in self.needs
        if not (semantic or "obstacles" in self.needs or self.freeze is not None):
            return Perception(np.zeros((0, 3), np.float32), None)  # a demo path needs no camera
        # The freeze zone needs the target even for a collision-only config.
        named = semantic or self.freeze is not None
        bounds = Region(self.config.field.lower, self.config.field.upper)
        return perceive(
            world,
            bounds,
            self.config.field.voxel_size,
            world.scene.task.instruction if named else None,
            self.renderer,
        )

    def _obstacles(self, world: World, seen: Perception) -> np.ndarray:
        """The perceived cloud less its neutral points (around the hand and the target)."""
        neutral = self.config.neutral
        grasp, _ = world.ee_pose()
        closed = world.joint_state()[1] < HOLD_OPENING
        radius = neutral.gripper_closed if closed else neutral.gripper_open
        mask = neutral_mask(seen.points, grasp, radius, seen.target_box, neutral.target_border)
        return seen.points[~mask]

    def _frozen(self, world: World, seen: Perception) -> bool:
        if self.freeze is None:
            return False
        distance = None
        if seen.target_box is not None:
            distance = box_distance(world.ee_pose()[0], *seen.target_box)
        return self.freeze.update(distance)

    def _place_path(self, world: World) -> None:
        if self.path is None:
            if self.wrist is not None:  # the task's recording, placed with its anchor
                self.path = self.wrist.placed(_anchor(world, self.wrist))
            elif self.demo is not None:  # else the config's own path, as it is
                self.path = np.array(self.demo.path, dtype=np.float64)

    def _setting(self, world: World, seen: Perception, device: Any) -> _Setting:
        """The re-plan's field and guidance from what it perceived."""
        start = time.perf_counter()
        cloud = self._obstacles(world, seen) if "obstacles" in self.needs else None
        obstacles = cloud if cloud is not None and len(cloud) else None
        field = self.fields.build(self.config, obstacles, device=device)
        occupied = None if obstacles is None else self.fields.occupied
        field_ms = (time.perf_counter() - start) * 1e3
        terms = self._terms(world, seen)
        table = table_top(world)
        guidance = build_guidance(replace(self.config, terms=terms), field, table)

        def judge(settings: LookaheadSettings) -> Guidance:
            """The guidance that scores a look-ahead: the re-plan's less the unscored terms."""
            scored = settings.scored(terms)
            if scored == terms:
                return guidance
            return build_guidance(replace(self.config, terms=scored), field, table)

        return _Setting(field, guidance, judge, field_ms, occupied)

    def _mode(
        self, world: World, context: Any, decoder: Any, setting: _Setting, generator: Any
    ) -> Mode:
        """A mode-conditioned policy's mode for this re-plan (the look-ahead's, or drawn)."""
        if self.lookahead is None:
            return self.modes.drawn(world, generator, self.policy.knows_front)
        guidance = setting.judge(self.lookahead)
        robot = decoder.robot
        occupied = setting.occupied
        return self.modes.chosen(self.policy, world, context, robot, guidance, generator, occupied)

    def next_mode(self, world: World, context: Any, decoder: Any, generator: Any) -> Mode | None:
        """The mode the next `plan` would commit to from here, chosen as it chooses it (and
        kept, as it keeps it), without sampling a chunk: the studio's preview shows it. None for
        a policy that takes no mode."""
        if not self.policy.conditioned:
            return None
        self._place_path(world)
        seen = self._perceive(world)
        if self._frozen(world, seen):  # plan's frozen re-plan: the base planner's draw
            return self.modes.drawn(world, generator, self.policy.knows_front)
        setting = self._setting(world, seen, decoder.robot.device)
        return self._mode(world, context, decoder, setting, generator)

    def plan(self, world, context, decoder, generator) -> Plan:
        self._place_path(world)
        seen = self._perceive(world)
        if self._frozen(world, seen):  # near the target: the policy's own grasp
            plan = self.base.plan(world, context, decoder, generator)
            plan.timings = {**seen.timings, **plan.timings}
            if self.records is not None:
                self.records.append({"step": world.step_count, "frozen": True})
            return plan
        device = decoder.robot.device  # run_episode's: the field and the sampler go beside it
        setting = self._setting(world, seen, device)
        field, guidance, judge = setting.field, setting.guidance, setting.judge
        mode_ms: dict[str, float] = {}
        if self.policy.conditioned:
            start = time.perf_counter()
            mode = self._mode(world, context, decoder, setting, generator)
            context = self.policy.with_mode(context, mode)
            mode_ms = {"modes": (time.perf_counter() - start) * 1e3}  # the look-ahead's share
        # An unconditioned policy's initial noise by the noise look-ahead, where the config asks
        # for it and the observation can be imagined; else the sampler scores the chunk alone.
        rollout = None
        sampler = self.config.sampler
        wanted = sampler.init_selection and sampler.init_lookahead
        if wanted and not self.policy.conditioned and imaginable(self.policy):
            settings = self.lookahead or LOOKAHEAD
            rollout = noise_lookahead(
                self.policy, decoder.robot, context, judge(settings), generator, settings
            )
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
            device=device,
            lookahead=rollout,
        )
        timings = {**seen.timings, "field": setting.field_ms, **mode_ms, **result.timings}
        if self.records is not None:
            self.records.append(_replan_record(world, seen, field, decoder, result, False))
            if self.policy.conditioned:
                self.records[-1]["mode"] = list(self.modes.mode or ())
                if self.modes.history:
                    scores = self.modes.history[-1][1]
                    named = {f"{s},{f}": e for (s, f), e in scores.items()}
                    self.records[-1]["mode_energies"] = named
        actions = to_numpy(self.policy.to_robot(result.actions[0], context))
        return Plan(actions, timings, self.modes.mode if self.policy.conditioned else None)

    def executed(self, world: World, actions: np.ndarray) -> None:
        if self.path is None or len(actions) == 0:
            return
        if self.robot is None:
            self.robot = robot_model(world.scene)
        ee = self.robot.forward(torch.as_tensor(actions[:, :7], dtype=torch.float32)).ee_pos
        path = torch.as_tensor(self.path, dtype=torch.float32)
        # the progress is the demo path's alignment's; a kind without its fields aligns as it does
        window = getattr(self.demo, "window", None)
        alignment: Alignment = getattr(self.demo, "alignment", "paper")
        self.progress = advance_progress(path, ee, self.progress, window, alignment)
