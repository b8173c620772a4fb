"""The look-ahead takes its last imagined chunks again for the same inputs (the studio's preview
after a slider moved a weight): the same scores and generator state as imagining anew, without a
policy call; any input changed, it imagines."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from energies.config import build_field, build_guidance
from energies.config import load as load_config
from studio.control import mode_choice
from studio.control.mode_choice import LOOKAHEAD, ModeChooser, forget_imagined
from studio.control.planner import table_top
from studio.control.rollout import robot_model
from studio.policies.checkpoint import load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import World

pytestmark = pytest.mark.usefixtures("one_torch_thread")
CONFIGS = Path(__file__).resolve().parents[2] / "studio" / "eval" / "configs"


@pytest.fixture(autouse=True)
def nothing_kept():
    forget_imagined()
    yield
    forget_imagined()


def test_the_same_inputs_take_the_last_chunks_and_give_the_same_bits(monkeypatch) -> None:
    policy = load_policy()
    scene = load_named("clutter_pick", 100)  # a calibration layout: four modes to choose from
    config = load_config(CONFIGS / "collision_narrow.json")
    robot = robot_model(scene)
    calls: list[int] = []
    imagine = mode_choice.imagine

    def counted(*args, **kwargs):
        calls.append(1)
        return imagine(*args, **kwargs)

    monkeypatch.setattr(mode_choice, "imagine", counted)
    with World(scene) as world:
        obstacles = [o for o in scene.objects if o.role == "obstacle"]
        points = np.stack([world.object_position(o.name) for o in obstacles])
        guidance = build_guidance(config, build_field(config, points), table_top(world))
        context = policy.prepare(observe(world))

        def choose(seed: int, weight_scale: float = 1.0):
            chooser, generator = ModeChooser(LOOKAHEAD), torch.Generator().manual_seed(seed)
            scaled = type(guidance)(
                [type(t)(t.name, t.weight * weight_scale, t.energy) for t in guidance.terms]
            )
            mode = chooser.chosen(policy, world, context, robot, scaled, generator)
            return mode, chooser.history[-1][1], generator.get_state()

        first = choose(0)
        assert len(calls) == 1
        again = choose(0)  # the same inputs: no policy call, the same bits
        assert len(calls) == 1
        assert again[0] == first[0] and again[1] == first[1]
        assert torch.equal(again[2], first[2])
        stronger = choose(0, weight_scale=3.0)  # a weight moved: scored again, not imagined
        assert len(calls) == 1
        assert any(e > 0.0 for e in first[1].values())  # the scores are not all zero
        assert stronger[1] == pytest.approx({m: 3.0 * e for m, e in first[1].items()}, rel=1e-5)
        forget_imagined()
        fresh = choose(0)  # imagined anew: what the kept chunks gave
        assert len(calls) == 2 and fresh[1] == first[1] and torch.equal(fresh[2], first[2])
        choose(1)  # another seed: other noise, imagined
        assert len(calls) == 3
        world.apply(np.asarray([*world.joint_state()[0], 0.04], dtype=np.float64))
        moved = policy.prepare(observe(world))
        assert not torch.equal(moved, context)
        context = moved
        choose(1)  # another observation: imagined
        assert len(calls) == 4
