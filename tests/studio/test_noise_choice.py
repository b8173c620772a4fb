"""The noise look-ahead (studio.control.noise_choice) on the bundled unconditioned policy: the
candidate kept against the imagined rollouts recomputed chunk by chunk, a seed's plan, the policies
whose observation can be imagined, and the refusal of a mode-conditioned policy."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder, SamplerSettings, sample
from energies.adapters import openpi_pi0
from energies.config import build_field, build_guidance
from energies.config import load as load_config
from energies.decoders import Unnormalizer
from energies.sampler import integrate
from energies.standins import StandInPi0
from studio.control.imagination import imaginable
from studio.control.mode_choice import LookaheadSettings
from studio.control.noise_choice import noise_lookahead
from studio.control.planner import GuidedPlanner, table_top
from studio.control.rollout import robot_model
from studio.policies.checkpoint import UNCONDITIONED, load_policy
from studio.policies.network import BasePolicy, FlowMatchingMLP, NetworkShape
from studio.policies.observation import imagined, observe
from studio.sim.scene import load_named
from studio.sim.world import CONTROL_HZ, World

pytestmark = pytest.mark.usefixtures("one_torch_thread")
CONFIGS = Path(__file__).resolve().parents[2] / "studio" / "eval" / "configs"
SCENE, SEED = "family_clutter", 1000  # a calibration layout: four obstacles around the cube


@pytest.fixture(scope="module")
def policy() -> BasePolicy:
    policy = load_policy(UNCONDITIONED)  # the MLP kept for the ablation: it takes no mode
    assert not policy.conditioned
    return policy


def _guidance(world: World):
    """collision.json over the obstacles' centres, the table's support plane."""
    config = load_config(CONFIGS / "collision.json")
    obstacles = [o for o in world.scene.objects if o.role == "obstacle"]
    points = np.stack([world.object_position(o.name) for o in obstacles])
    return build_guidance(config, build_field(config, points), table_top(world))


def test_the_candidate_kept_has_the_lowest_imagined_energy(policy: BasePolicy) -> None:
    """Three candidates, each denoised in `steps` unguided steps, rolled out by hand for three
    chunks (the observation after 8 executed targets, the policy's own prepare, the replayed
    noise shared across candidates) and scored chunk by chunk: the sampler's init_energies are
    those energies and the noise kept is the argmin."""
    scene = load_named(SCENE, SEED)
    robot = robot_model(scene)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        guidance = _guidance(world)
    look = LookaheadSettings(chunks=3, samples=2, execute=8)
    settings = SamplerSettings(steps=10, init_candidates=3, init_lookahead=True)
    decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
    generator = torch.Generator().manual_seed(3)
    rollout = noise_lookahead(policy, robot, context, guidance, generator, look)
    result = sample(policy, decoder, guidance, context, 1, settings, generator, lookahead=rollout)

    replay = torch.Generator().manual_seed(3)
    candidates = torch.randn((1, 3, 16, 8), generator=replay)[0]
    later = [torch.randn((2, 16, 8), generator=replay) for _ in range(2)]  # chunks 1 and 2
    robot_units = JointPositionDecoder(robot, Unnormalizer("mean_std", [0.0] * 8, [1.0] * 8))
    expected = torch.zeros(3)
    for n in range(3):
        for k in range(2):
            told = context
            chunk = policy.to_robot(integrate(policy, candidates[n : n + 1], 10, told)[0], told)
            total = 0.0
            for step in range(3):
                if step:
                    clean = integrate(policy, later[step - 1][k : k + 1], 10, told)
                    chunk = policy.to_robot(clean[0], told)
                total += float(guidance(robot_units(chunk[None])).total[0])
                ee = robot.forward(chunk[6:8, :7]).ee_pos
                after = imagined(policy.raw_observation(told), chunk[7:8, :7], chunk[7:8, 7],
                                 ee[1:], (ee[1:] - ee[:1]) * CONTROL_HZ)  # fmt: skip
                told = policy.prepare(after[0].numpy())
            expected[n] += total / 2
    assert result.init_energies is not None
    torch.testing.assert_close(result.init_energies[0], expected, rtol=1e-4, atol=1e-4)
    assert expected.max() - expected.min() > 1.0  # the candidates lead to different places
    best = int(expected.argmin())
    assert torch.equal(result.noise[0], candidates[best])
    assert result.timings["lookahead"] > 0.0


def test_a_seed_gives_the_same_plan_and_another_seed_another(policy: BasePolicy) -> None:
    """The look-ahead's later noise comes from the episode's generator: the same seed replans
    the same chunk, another seed draws other candidates and rollouts."""
    config = load_config(CONFIGS / "collision.json")
    config = replace(config, sampler=replace(config.sampler, init_lookahead=True))
    scene = load_named(SCENE, SEED)
    robot = robot_model(scene)
    plans = []
    with World(scene) as world:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
        for seed in (5, 5, 6):
            planner = GuidedPlanner(policy, config)
            plan = planner.plan(world, context, decoder, torch.Generator().manual_seed(seed))
            assert "lookahead" in plan.timings
            plans.append(plan.actions)
    assert np.array_equal(plans[0], plans[1])
    assert not np.allclose(plans[0], plans[2])


def test_only_a_base_policy_has_an_imaginable_observation(policy: BasePolicy) -> None:
    """A VLA through the adapters sees images the look-ahead cannot imagine (the sampler scores
    its chunks alone, tests/energies/test_adapters.py); a mode-conditioned policy is told its mode
    and is refused."""
    model = StandInPi0()
    assert imaginable(policy)
    assert not imaginable(openpi_pi0(model, model.embed_prefix, action_dim=8, horizon=15))
    conditioned = BasePolicy(FlowMatchingMLP(NetworkShape(observation_dim=65 + 9)), modes=True)
    assert imaginable(conditioned)
    context = torch.zeros(1, 65 + 9)
    robot = robot_model(load_named(SCENE, SEED))
    with pytest.raises(ValueError, match="unconditioned"):
        noise_lookahead(conditioned, robot, context, _no_guidance(), torch.Generator())


def _no_guidance():
    from energies import Guidance

    return Guidance([])
