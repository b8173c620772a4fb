"""The mode a preview plans in: the one the rollout's first re-plan from the same world commits
to, chosen by the planner itself (GuidedPlanner.next_mode) with the generator run_episode seeds
with the scene seed, and the look-ahead that chose it, for the Look-ahead view.

One computation: the view's paths and energies are the chooser's own (ModeChooser.imagined), so
the preview, its view and the rollout agree on the mode.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import torch

from energies.config import GuidanceConfig
from energies.robot import Panda
from studio.app.lookahead_view import LookaheadView, mode_view
from studio.app.preview import decoder_for
from studio.control.planner import GuidedPlanner
from studio.policies.modes import Mode
from studio.sim.world import World


@dataclass(frozen=True)
class PlannedMode:
    mode: Mode | None  # None: the policy takes no mode
    scores: dict[Mode, float] | None  # each mode's look-ahead energy (None when drawn)
    view: LookaheadView | None  # the look-ahead that chose it (None when drawn)


def planned_mode(
    policy: Any, world: World, config: GuidanceConfig, robot: Panda, context: Any, seed: int
) -> PlannedMode:
    """The mode the rollout's first re-plan from `world` commits to, for a mode-conditioned
    policy (`seed`: the scene seed, as run_episode seeds its generator); `robot` on the
    preview's device."""
    if not getattr(policy, "conditioned", False):
        return PlannedMode(None, None, None)
    planner = GuidedPlanner(policy, config)
    decoder = decoder_for(policy, robot, context)
    generator = torch.Generator().manual_seed(seed)
    mode = planner.next_mode(world, context, decoder, generator)
    chooser = planner.modes
    if mode is None or not chooser.history or chooser.imagined is None:
        return PlannedMode(mode, None, None)  # drawn (no look-ahead, or frozen)
    modes, imagined = chooser.imagined
    view = mode_view(modes, imagined, mode, robot)
    return PlannedMode(mode, chooser.history[-1][1], view)
