"""The bundled base policy: FlowMatchingMLP and BasePolicy behind the FlowPolicy protocol."""

from __future__ import annotations

import math

import pytest
import torch
from torch import Tensor

from energies import FlowPolicy, PolicySpec
from energies.sampler import integrate
from studio.policies import (
    BasePolicy,
    ChunkTransformer,
    FlowMatchingMLP,
    NetworkShape,
    TransformerShape,
)
from studio.policies.network import time_embedding
from studio.policies.observation import OBSERVATION_DIM

TINY = NetworkShape(
    horizon=4, action_dim=2, observation_dim=3, width=64, blocks=2, condition_width=32
)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_base_policy_is_a_flow_policy_with_the_network_spec() -> None:
    """BasePolicy satisfies the runtime-checkable FlowPolicy and reports the network's H and D."""
    torch.manual_seed(0)
    policy = BasePolicy(FlowMatchingMLP(), steps=7)
    assert isinstance(policy, FlowPolicy)
    assert policy.spec == PolicySpec(16, 8, "joint_position", 7)


def _mlp() -> BasePolicy:
    torch.manual_seed(0)
    return BasePolicy(FlowMatchingMLP())


def _small_transformer() -> BasePolicy:
    torch.manual_seed(0)
    return BasePolicy(ChunkTransformer(TransformerShape(width=64, layers=2, heads=4)))


@pytest.mark.parametrize("make", [_mlp, _small_transformer], ids=["mlp", "transformer"])
def test_velocity_shape_and_dependence_on_actions_tau_and_observation(make) -> None:
    """Either network maps (B, 16, 8) chunks to (B, 16, 8) finite velocities; changing the
    actions, τ or the observation each changes the output; and each chunk's velocity is that
    chunk's alone (no mixing across the batch)."""
    policy = make()
    generator = torch.Generator().manual_seed(1)
    actions = torch.randn(5, 16, 8, generator=generator)
    tau = torch.full((5,), 0.3)
    observation = torch.randn(OBSERVATION_DIM, generator=generator)
    context = policy.prepare(observation)
    with torch.no_grad():
        base = policy.velocity(actions, tau, context)
        moved_actions = policy.velocity(actions + 0.5, tau, context)
        moved_tau = policy.velocity(actions, torch.full((5,), 0.8), context)
        moved_observation = policy.velocity(actions, tau, policy.prepare(observation + 1.0))
        alone = policy.velocity(actions[2:3], tau[2:3], context)
    assert base.shape == (5, 16, 8)
    assert bool(torch.isfinite(base).all())
    for changed in (moved_actions, moved_tau, moved_observation):
        assert (changed - base).abs().max().item() > 1e-3
    torch.testing.assert_close(alone[0], base[2], atol=1e-5, rtol=1e-5)


def test_velocity_broadcasts_the_context_and_keeps_chunks_apart() -> None:
    """One observation's context serves any batch; each chunk's velocity equals that chunk alone."""
    torch.manual_seed(0)
    policy = BasePolicy(FlowMatchingMLP(TINY))
    generator = torch.Generator().manual_seed(2)
    actions = torch.randn(6, 4, 2, generator=generator)
    tau = torch.rand(6, generator=generator)
    context = policy.prepare(torch.tensor([0.1, 0.2, 0.3]))
    assert context.shape == (1, 3)
    with torch.no_grad():
        together = policy.velocity(actions, tau, context)
        for b in range(6):
            alone = policy.velocity(actions[b : b + 1], tau[b : b + 1], context)
            torch.testing.assert_close(alone[0], together[b], atol=1e-5, rtol=1e-5)


def test_prepare_normalises_and_rejects_a_wrong_size_observation() -> None:
    """prepare returns (o − mean) / std as (1, O) and refuses an observation of the wrong size."""
    mean, std = torch.tensor([1.0, 2.0, 3.0]), torch.tensor([2.0, 4.0, 0.5])
    policy = BasePolicy(FlowMatchingMLP(TINY), mean, std)
    got = policy.prepare(torch.tensor([3.0, 2.0, 2.0]))
    torch.testing.assert_close(got, torch.tensor([[1.0, 0.0, -2.0]]), atol=0, rtol=0)
    with pytest.raises(ValueError, match=r"observation must have 3 values, got 4"):
        policy.prepare(torch.zeros(4))
    with pytest.raises(
        ValueError, match=rf"observation must have {OBSERVATION_DIM} values, got 35"
    ):
        BasePolicy(FlowMatchingMLP()).prepare(torch.zeros(35))


def test_time_embedding_is_sinusoidal_in_tau() -> None:
    """At τ = 0 the features are [0…0, 1…1]; at τ = 1 the lowest frequency gives sin(π), cos(π)."""
    features = time_embedding(torch.tensor([0.0, 1.0]), 8)
    torch.testing.assert_close(features[0], torch.tensor([0.0] * 4 + [1.0] * 4), atol=0, rtol=0)
    assert features[1, 0].item() == pytest.approx(math.sin(math.pi), abs=1e-6)
    assert features[1, 4].item() == pytest.approx(math.cos(math.pi), abs=1e-6)


MODE = torch.linspace(-1.0, 1.0, 8).reshape(4, 2)  # the one clean chunk, (H, D)
OBSERVATION = torch.tensor([0.5, -0.2, 0.1])


def flow_matching_loss(network: FlowMatchingMLP, generator: torch.Generator, count: int) -> Tensor:
    """‖v(τA¹ + (1 − τ)A⁰, τ, o) − (A¹ − A⁰)‖² on A¹ ~ N(MODE, 0.05²), A⁰ ~ N(0, I)."""
    clean = MODE + 0.05 * torch.randn(count, 4, 2, generator=generator)
    noise = torch.randn(count, 4, 2, generator=generator)
    tau = torch.rand(count, generator=generator)
    t = tau[:, None, None]
    prediction = network(t * clean + (1 - t) * noise, tau, OBSERVATION.expand(count, -1))
    return ((prediction - (clean - noise)) ** 2).mean()


def test_training_on_one_mode_lowers_the_loss_and_samples_the_mode() -> None:
    """300 Adam steps on a one-mode dataset cut the held-out flow-matching loss by far, and the
    trained BasePolicy's samples gather at that mode."""
    torch.manual_seed(0)
    network = FlowMatchingMLP(TINY)
    with torch.no_grad():
        before = flow_matching_loss(network, torch.Generator().manual_seed(99), 512).item()
    optimiser = torch.optim.Adam(network.parameters(), lr=1e-3)
    generator = torch.Generator().manual_seed(1)
    for _ in range(300):
        loss = flow_matching_loss(network, generator, 128)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    with torch.no_grad():
        after = flow_matching_loss(network, torch.Generator().manual_seed(99), 512).item()
    assert after < 0.2 * before, (before, after)

    policy = BasePolicy(network, steps=10)
    context = policy.prepare(OBSERVATION)
    noise = torch.randn(256, 4, 2, generator=torch.Generator().manual_seed(3))
    actions = integrate(policy, noise, policy.spec.default_steps, context)
    torch.testing.assert_close(actions.mean(0), MODE, atol=0.1, rtol=0)
    assert actions.std(0).max().item() < 0.3  # noise has std 1; the data 0.05
