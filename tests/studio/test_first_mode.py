"""A checkpoint that keeps its first mode (`keeps_first_mode`): the look-ahead chooses once, at
the first guided re-plan, and later re-plans keep that mode and imagine nothing."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch

from energies.config import build_field, build_guidance
from energies.config import load as load_config
from studio.control.mode_choice import LOOKAHEAD, ModeChooser, committed, modes_of
from studio.control.planner import GuidedPlanner, table_top
from studio.control.rollout import robot_model
from studio.policies.checkpoint import load_policy, save_policy
from studio.policies.network import BasePolicy, FlowMatchingMLP, NetworkShape
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import World

pytestmark = pytest.mark.usefixtures("one_torch_thread")
ROOT = Path(__file__).resolve().parents[2]
CHECKPOINTS = ROOT / "studio" / "policies" / "checkpoints"


def test_the_bundled_checkpoint_keeps_its_first_mode_and_the_others_do_not() -> None:
    policy = load_policy()
    assert policy.keeps_first_mode and policy.conditioned and policy.yaw_target
    assert policy.knows_front  # it was shown reaches from the front
    assert committed(LOOKAHEAD, policy).keep_below == math.inf
    other = load_policy(CHECKPOINTS / "modes_reach.pt")
    assert not other.keeps_first_mode and committed(LOOKAHEAD, other) == LOOKAHEAD
    config = load_config(ROOT / "studio" / "eval" / "configs" / "collision_narrow.json")
    assert GuidedPlanner(policy, config).modes.settings.keep_below == math.inf
    assert GuidedPlanner(other, config).modes.settings == LOOKAHEAD


def test_the_flag_round_trips_and_needs_a_mode_network(tmp_path: Path) -> None:
    shape = NetworkShape(observation_dim=65 + 9, width=16, blocks=1, condition_width=8)
    policy = BasePolicy(FlowMatchingMLP(shape), modes=True, keeps_first_mode=True)
    save_policy(policy, tmp_path / "p.pt", {})
    assert load_policy(tmp_path / "p.pt").keeps_first_mode
    with pytest.raises(ValueError, match="keeps_first_mode needs a mode-conditioned network"):
        BasePolicy(FlowMatchingMLP(NetworkShape()), keeps_first_mode=True)


def test_after_the_first_choice_nothing_is_imagined_and_the_mode_holds() -> None:
    """clutter_pick seed 100 with the bundled checkpoint and collision_narrow.json: the first choice
    scores every mode by its look-ahead; the next ones keep it without drawing any noise; a
    chooser without the rule, holding the same mode, imagines every mode again."""
    policy = load_policy()
    scene = load_named("clutter_pick", 100)
    config = load_config(ROOT / "studio" / "eval" / "configs" / "collision_narrow.json")
    robot = robot_model(scene)
    with World(scene) as world:
        obstacles = [o for o in scene.objects if o.role == "obstacle"]
        points = np.stack([world.object_position(o.name) for o in obstacles])
        guidance = build_guidance(config, build_field(config, points), table_top(world))
        context = policy.prepare(observe(world))
        options = modes_of(world, policy.knows_front)
        assert len(options) > 1
        chooser = ModeChooser(committed(LOOKAHEAD, policy))
        generator = torch.Generator().manual_seed(0)
        first = chooser.chosen(policy, world, context, robot, guidance, generator)
        assert set(chooser.history[0][1]) == set(options)  # every mode was scored
        for _ in range(3):
            before = generator.get_state()
            assert chooser.chosen(policy, world, context, robot, guidance, generator) == first
            assert torch.equal(generator.get_state(), before)  # no imagined rollout drew noise
        assert [scores for _, scores in chooser.history[1:]] == [{}, {}, {}]
        # Without the rule the same chooser, holding the same mode, imagines every mode again.
        switching = ModeChooser(LOOKAHEAD)
        switching.mode = first
        switching.chosen(policy, world, context, robot, guidance, generator)
        assert set(switching.history[0][1]) == set(options)
