"""The chunk transformer (architecture "transformer"; its velocity's shape and conditioning are
tested with the MLP's in test_network.py): size, checkpoint round
trip and the old-checkpoint default, seeded sampling, guidance through its Jacobian, training."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest
import torch

from energies import (
    AttractorEnergy,
    FlowPolicy,
    Guidance,
    JointPositionDecoder,
    Panda,
    SamplerSettings,
    Term,
    sample,
)
from studio.policies import BasePolicy, ChunkTransformer, TransformerShape, build_network
from studio.policies.checkpoint import load_policy, save_policy
from studio.policies.demos import ChunkDataset
from studio.policies.observation import OBSERVATION_DIM
from studio.policies.train import TrainSettings, flow_matching_loss, train

SMALL = TransformerShape(width=64, layers=2, heads=4, observation_tokens=2)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def small_policy(seed: int = 0) -> BasePolicy:
    torch.manual_seed(seed)
    return BasePolicy(ChunkTransformer(SMALL))


def test_default_transformer_has_a_few_million_parameters_and_the_policy_spec() -> None:
    """Width 256, 4 layers, 4 heads: between 2 and 8 million parameters, H = 16, D = 8."""
    torch.manual_seed(0)
    network = build_network("transformer")
    count = sum(p.numel() for p in network.parameters())
    assert 2e6 < count < 8e6, count
    policy = BasePolicy(network)
    assert isinstance(policy, FlowPolicy)
    assert (policy.spec.horizon, policy.spec.action_dim) == (16, 8)
    with pytest.raises(ValueError, match="architecture must be one of"):
        build_network("resnet")


def test_checkpoint_round_trip_gives_identical_velocities(tmp_path: Path) -> None:
    """save → load rebuilds a ChunkTransformer of the same shape with the same velocities
    (atol 0); a payload without the architecture field (the old format) loads as the MLP."""
    policy = small_policy(3)
    path = tmp_path / "transformer.pt"
    save_policy(policy, path, {"architecture": "transformer"})
    again = load_policy(path)
    assert isinstance(again.network, ChunkTransformer)
    assert again.network.shape == SMALL
    generator = torch.Generator().manual_seed(4)
    actions = torch.randn(3, 16, 8, generator=generator)
    tau = torch.rand(3, generator=generator)
    context = policy.prepare(torch.randn(OBSERVATION_DIM, generator=generator))
    with torch.no_grad():
        torch.testing.assert_close(
            again.velocity(actions, tau, context),
            policy.velocity(actions, tau, context),
            atol=0,
            rtol=0,
        )

    payload = torch.load(path, weights_only=True)
    payload["architecture"] = "resnet"
    torch.save(payload, tmp_path / "bad.pt")
    with pytest.raises(ValueError, match="architecture must be one of"):
        load_policy(tmp_path / "bad.pt")

    torch.manual_seed(0)
    mlp = BasePolicy(build_network("mlp", width=32, blocks=1, condition_width=16))
    save_policy(mlp, tmp_path / "mlp.pt", {})
    old = torch.load(tmp_path / "mlp.pt", weights_only=True)
    assert old.pop("architecture") == "mlp"
    torch.save(old, tmp_path / "old.pt")
    loaded = load_policy(tmp_path / "old.pt")
    assert type(loaded.network).__name__ == "FlowMatchingMLP"
    assert asdict(loaded.network.shape) == asdict(mlp.network.shape)


def test_seeded_sampling_gives_identical_chunks() -> None:
    """The same generator seed gives the same chunks twice; another seed other chunks."""
    policy = small_policy()
    context = policy.prepare(torch.zeros(OBSERVATION_DIM))
    decoder = JointPositionDecoder(Panda(), policy.unnormalizer(context))

    def chunks(seed: int) -> torch.Tensor:
        generator = torch.Generator().manual_seed(seed)
        return sample(policy, decoder, None, context, 2, generator=generator).actions

    first = chunks(5)
    assert torch.equal(first, chunks(5))
    assert not torch.allclose(first, chunks(6))


def test_guidance_through_the_transformer_jacobian_lowers_an_attractor_energy() -> None:
    """jacobian="policy" backpropagates through ChunkTransformer.velocity: from the same noise
    the guided chunks end closer to an end-effector target than the unguided ones, and the
    gradient really flows through the network (it differs from the identity-Jacobian result)."""
    policy = small_policy()
    context = policy.prepare(torch.zeros(OBSERVATION_DIM))
    decoder = JointPositionDecoder(Panda(), policy.unnormalizer(context))
    guidance = Guidance([Term("attractor", 1.0, AttractorEnergy((0.4, 0.3, 0.3), sigma=0.1))])
    noise = torch.randn(4, 16, 8, generator=torch.Generator().manual_seed(7))
    settings = SamplerSettings(steps=6, init_selection=False, clip=20.0, jacobian="policy")
    guided = sample(policy, decoder, guidance, context, 4, settings, noise=noise)
    unguided = sample(policy, decoder, None, context, 4, SamplerSettings(steps=6), noise=noise)
    identity = sample(
        policy,
        decoder,
        guidance,
        context,
        4,
        SamplerSettings(steps=6, init_selection=False, clip=20.0, jacobian="identity"),
        noise=noise,
    )
    before = guidance(decoder(unguided.actions)).total
    after = guided.energy
    assert bool(torch.isfinite(after).all())
    assert (after < before).all(), (before, after)
    assert after.mean().item() < 0.3 * before.mean().item(), (before, after)
    assert (guided.actions - identity.actions).abs().max().item() > 1e-4


@pytest.mark.slow  # a training run
def test_a_short_training_run_lowers_the_flow_matching_loss() -> None:
    """train() with architecture "transformer": 200 iterations on a small synthetic dataset of
    two chunk modes chosen by the observation cut the held-out loss well below its start, and
    the policy it returns is a ChunkTransformer with the data's sizes."""
    rng = np.random.default_rng(0)
    count, horizon = 256, 16
    observations = rng.normal(size=(count, 12)).astype(np.float32)
    ramp = np.linspace(0.0, 1.0, horizon, dtype=np.float32)[:, None]
    direction = np.where(observations[:, :1] > 0, 1.0, -1.0).astype(np.float32)
    chunks = observations[:, None, :8] + direction[:, None] * ramp * np.arange(1, 9) * 0.1
    chunks = (chunks + 0.01 * rng.normal(size=chunks.shape)).astype(np.float32)
    data = ChunkDataset(observations, chunks, episodes=count, failed=0)
    settings = TrainSettings(iterations=200, batch=64, architecture="transformer")
    shape = TransformerShape(
        horizon=horizon, action_dim=8, observation_dim=12, width=64, layers=2, heads=4
    )
    policy, losses = train(data, settings, shape=shape)
    assert isinstance(policy.network, ChunkTransformer)
    assert policy.network.shape == shape
    assert len(losses) == 2
    # Held-out loss in the policy's normalised units, before (a fresh network) and after.
    obs = (torch.as_tensor(observations) - policy.observation_mean) / policy.observation_std
    rel = torch.as_tensor(chunks) - torch.as_tensor(observations)[:, None, :8]
    clean = (rel - policy.action_mean) / policy.action_std
    torch.manual_seed(0)
    fresh = ChunkTransformer(shape)
    with torch.no_grad():
        start = flow_matching_loss(fresh, clean, obs, torch.Generator().manual_seed(9)).item()
        end = flow_matching_loss(
            policy.network, clean, obs, torch.Generator().manual_seed(9)
        ).item()
    assert end < 0.3 * start, (start, end)


def test_train_settings_reject_an_unknown_architecture() -> None:
    with pytest.raises(ValueError, match="TrainSettings.architecture must be one of"):
        TrainSettings(architecture="resnet")  # type: ignore[arg-type]
