"""The adapters against a stand-in with LeRobot's / openpi's signatures and conventions."""

from __future__ import annotations

from dataclasses import replace

import pytest
import torch

from energies import (
    AttractorEnergy,
    Guidance,
    JointPositionDecoder,
    Panda,
    SamplerSettings,
    Term,
    sample,
)
from energies.adapters import (
    DenoiseStepPolicy,
    JointVelocityDecoder,
    StateOffsetDecoder,
    lerobot_pi0,
    openpi_pi0,
)
from energies.robot import READY_Q
from energies.standins import StandInPi0

F64 = torch.float64


def standin_and_policy(horizon: int = 15):
    model = StandInPi0(horizon=horizon).double()
    state = torch.tensor([[0.1, -0.2, 0.3, -0.4, 0.5, 0.0, 0.2, 0.04]], dtype=F64)
    policy = openpi_pi0(model, model.embed_prefix, action_dim=8, horizon=horizon)
    return model, state, policy


def test_unguided_sampling_matches_the_models_own_sample_actions():
    """Same noise: our sampler over the adapter and the stand-in's no_grad t = 1 → 0 loop give
    the same chunk (first 8 of 32 dims); the padding dims stay those of the noise path."""
    model, state, policy = standin_and_policy()
    noise = torch.randn(3, 15, 32, generator=torch.Generator().manual_seed(0), dtype=F64)
    theirs = model.sample_actions(state, noise.clone(), num_steps=10)
    noise[..., 8:] = 0.0  # the adapter pads with zeros; the dims are independent
    ours = sample(
        policy, _identity_decoder(), None, policy.prepare(state), 3, SamplerSettings(steps=10),
        noise=noise[..., :8].clone(), dtype=F64,
    ).actions  # fmt: skip
    torch.testing.assert_close(ours, theirs[..., :8], atol=1e-9, rtol=0)


class _identity_decoder:
    """Reads (B, H, 8) as end-effector positions from the first 3 dims (for the attractor)."""

    def __call__(self, actions):
        from energies.trajectory import RobotTrajectory

        b, h = actions.shape[:2]
        x = actions[..., :3]
        return RobotTrajectory(
            x, torch.eye(3, dtype=x.dtype).expand(b, h, 3, 3), x[:, :, None],
            torch.zeros(1, dtype=x.dtype), actions[..., 7],
        )  # fmt: skip


def test_guidance_steers_the_adapted_model_and_gradients_reach_through_denoise_step():
    """A guided sample ends nearer the attractor than the unguided one from the same noise, and
    the velocity keeps its graph even when called inside no_grad, as a guided sampler needs."""
    model, state, policy = standin_and_policy()
    target = torch.tensor([0.6, 0.0, 0.4], dtype=F64)
    guidance = Guidance([Term("target", 1.0, AttractorEnergy(target, sigma=0.2))])
    settings = SamplerSettings(steps=10, init_selection=False, clip=5.0)
    noise = torch.randn(4, 15, 8, generator=torch.Generator().manual_seed(1), dtype=F64)
    context = policy.prepare(state)
    guided = sample(policy, _identity_decoder(), guidance, context, 4, settings, noise=noise)
    plain = sample(policy, _identity_decoder(), None, context, 4, settings, noise=noise)
    energy = guidance(_identity_decoder()(guided.actions)).total
    assert torch.all(energy < guidance(_identity_decoder()(plain.actions)).total)
    leaf = noise.clone().requires_grad_(True)
    with torch.no_grad():
        v = policy.velocity(leaf, torch.full((4,), 0.3, dtype=F64), context)
    (g,) = torch.autograd.grad(v.sum(), leaf)
    tau, s2 = 0.3, 0.3**2  # ∂v/∂x = (τs² − t)/(τ²s² + t²) with t = 1 − τ
    slope = (tau * s2 - (1 - tau)) / (tau * tau * s2 + (1 - tau) ** 2)
    torch.testing.assert_close(g, torch.full_like(g, slope))
    assert all(p.grad is None for p in model.parameters())  # the model itself is not trained


def test_lerobot_adapter_takes_the_policy_model_and_checks_its_width():
    model, state, _ = standin_and_policy(horizon=50)

    class LeRobotPolicy:  # LeRobot's PI0Policy keeps its flow model in .model
        pass

    wrapper = LeRobotPolicy()
    wrapper.model = model  # type: ignore[attr-defined]
    policy = lerobot_pi0(wrapper, model.embed_prefix, action_dim=8)
    assert policy.spec.horizon == 50 and policy.spec.action_dim == 8
    v = policy.velocity(
        torch.zeros(2, 50, 8, dtype=F64), torch.tensor([0.5, 0.5]), policy.prepare(state)
    )
    mu = model.clean_action(state)[..., :8]
    # at x = 0, τ = 0.5: v = μ + (τs² − t)/(τ²s² + t²)·(−τμ)
    s2 = 0.09
    expected = mu * (1 - 0.5 * (0.5 * s2 - 0.5) / (0.25 * s2 + 0.25))
    torch.testing.assert_close(v, expected.expand(2, -1, -1))
    with pytest.raises(ValueError, match="action_dim"):
        DenoiseStepPolicy(model.denoise_step, model.embed_prefix, 50, 33)


def test_joint_velocity_decoder_integrates_droid_chunks():
    robot = Panda(dtype=F64)
    q0 = torch.tensor(READY_Q, dtype=F64)
    actions = torch.zeros(1, 15, 8, dtype=F64)
    actions[0, :, 0] = 2.0  # clamped to 1: joint 1 turns 0.05 rad a step
    actions[0, :, 7] = 1.0  # closed
    decoded = JointVelocityDecoder(robot, q0)(actions)
    q = q0.expand(15, 7).clone()
    q[:, 0] = q0[0] + 0.05 * torch.arange(1, 16, dtype=F64)
    expected = JointPositionDecoder(robot)(torch.cat([q, torch.zeros(15, 1, dtype=F64)], -1)[None])
    torch.testing.assert_close(decoded.ee_pos, expected.ee_pos)


def test_state_offset_decoder_adds_the_state_to_the_masked_dims():
    robot = Panda(dtype=F64)
    state = torch.tensor([*READY_Q, 0.0], dtype=F64)
    mask = torch.tensor([1.0] * 7 + [0.0], dtype=F64)
    relative = torch.zeros(1, 4, 8, dtype=F64)
    relative[..., 7] = 0.03
    decoded = StateOffsetDecoder(JointPositionDecoder(robot), state, mask)(relative)
    absolute = state * mask + relative
    torch.testing.assert_close(decoded.ee_pos, JointPositionDecoder(robot)(absolute).ee_pos)


def test_the_lookahead_without_a_rollout_scores_the_adapted_models_full_chunks():
    """A VLA's observation cannot be imagined, so init_lookahead scores each candidate's fully
    denoised chunk alone: init_energies are the attractor's energies of the stand-in's own
    10-step sample_actions from each noise (not of its 2-step ones, the paper's selection), and
    the noise kept is their argmin."""
    model, state, policy = standin_and_policy()
    target = torch.tensor([0.3, -0.2, 0.1], dtype=F64)
    guidance = Guidance([Term("target", 1.0, AttractorEnergy(target, sigma=0.2))])
    candidates = torch.randn(1, 6, 15, 8, generator=torch.Generator().manual_seed(4), dtype=F64)
    padded = torch.cat([candidates[0], torch.zeros(6, 15, 24, dtype=F64)], -1)
    context = policy.prepare(state)

    def energies(steps: int) -> torch.Tensor:
        chunks = model.sample_actions(state.expand(6, -1), padded.clone(), num_steps=steps)
        return guidance(_identity_decoder()(chunks[..., :8])).total

    full, two = energies(10), energies(2)
    settings = SamplerSettings(steps=10, init_candidates=6, init_steps=2, init_lookahead=True)
    result = sample(policy, _identity_decoder(), guidance, context, 1, settings, noise=candidates)
    assert result.init_energies is not None
    torch.testing.assert_close(result.init_energies[0], full, atol=1e-9, rtol=1e-9)
    assert not torch.allclose(full, two, atol=1e-3)
    assert torch.equal(result.noise[0], candidates[0, int(full.argmin())])
    paper = sample(policy, _identity_decoder(), guidance, context, 1,
                   replace(settings, init_lookahead=False), noise=candidates)  # fmt: skip
    assert paper.init_energies is not None
    torch.testing.assert_close(paper.init_energies[0], two, atol=1e-9, rtol=1e-9)
