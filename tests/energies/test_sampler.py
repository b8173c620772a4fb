"""The guided flow sampler against analytic answers: conventions, a Gaussian mixture,
initial-noise selection and the two Jacobian modes (policies and decoder in flow_fixtures)."""

from __future__ import annotations

import math
from itertools import pairwise

import pytest
import torch
from flow_fixtures import (
    F64,
    MIXTURE_MEANS,
    MIXTURE_STD,
    MODE,
    ConstantVelocityPolicy,
    PointDecoder,
    PointMassPolicy,
    attractor_gradient,
    attractor_guidance,
    mixture_velocity,
    norm_clip,
    seeded,
    two_mode_policy,
)
from torch import Tensor

from energies import (
    AttractorEnergy,
    FlowPolicy,
    Guidance,
    RobotTrajectory,
    SamplerSettings,
    Term,
    sample,
)

# ---------------------------------------------------------------------------------------------
# 1. Convention pins


def test_test_policies_satisfy_the_protocol() -> None:
    """Every test-local policy is a FlowPolicy (so the pins below drive the public protocol)."""
    for policy in (
        ConstantVelocityPolicy(torch.ones(2, 3)),
        PointMassPolicy(torch.zeros(2, 3)),
        two_mode_policy(),
    ):
        assert isinstance(policy, FlowPolicy)


@pytest.mark.parametrize("steps", [1, 3, 10, 37])
def test_constant_velocity_integrates_exactly(steps: int) -> None:
    """From noise n a constant velocity c ends at n + c for any step count (τ: 0 → 1, δ = 1/k)."""
    c = torch.tensor([[0.5, -1.0, 2.0], [3.0, 0.25, -0.75]], dtype=F64)
    policy = ConstantVelocityPolicy(c)
    noise = torch.randn(4, 2, 3, generator=seeded(1), dtype=F64)
    result = sample(
        policy, PointDecoder(), None, None, 4, SamplerSettings(steps=steps), noise=noise
    )
    torch.testing.assert_close(result.actions, noise + c, atol=1e-6, rtol=0)
    torch.testing.assert_close(result.noise, noise, atol=0, rtol=0)


@pytest.mark.parametrize("steps", [1, 4, 10])
def test_point_mass_tweedie_is_the_point_at_every_step(steps: int) -> None:
    """With v = (μ − A)/(1 − τ), Ã = A + (1 − τ)v = μ at every traced step; the sample ends at μ."""
    point = torch.tensor([[0.3, -0.2, 0.9], [1.0, 0.5, -0.4], [0.0, 0.1, 0.2]], dtype=F64)
    policy = PointMassPolicy(point)
    noise = torch.randn(5, 3, 3, generator=seeded(2), dtype=F64)
    result = sample(
        policy, PointDecoder(), None, None, 5, SamplerSettings(steps=steps), noise=noise, trace=True
    )
    assert len(result.trace) == steps
    for record in result.trace:
        torch.testing.assert_close(record.clean, point.expand(5, 3, 3), atol=1e-10, rtol=0)
        torch.testing.assert_close(
            record.trajectory.ee_pos, point.expand(5, 3, 3), atol=1e-10, rtol=0
        )
    torch.testing.assert_close(result.actions, point.expand(5, 3, 3), atol=1e-10, rtol=0)


def test_zero_weight_guidance_gives_the_unguided_sample_and_trace() -> None:
    """A guidance whose only weight is λ = 0 (a slider at zero) leaves the flow unguided.

    The sample equals the unguided one, the trace holds Ã = μ for the point mass at every step,
    and the unweighted attractor energy is still reported.
    """
    point = torch.tensor([[0.3, -0.2, 0.9], [1.0, 0.5, -0.4]], dtype=F64)
    policy = PointMassPolicy(point)
    noise = torch.randn(3, 2, 3, generator=seeded(3), dtype=F64)
    settings = SamplerSettings(steps=5, init_selection=False)
    guidance = attractor_guidance((0.0, 0.0, 0.0), weight=0.0)
    result = sample(policy, PointDecoder(), guidance, None, 3, settings, noise=noise, trace=True)
    assert [r.tau for r in result.trace] == pytest.approx([k / 5 for k in range(5)])
    for record in result.trace:
        torch.testing.assert_close(record.clean, point.expand(3, 2, 3), atol=1e-10, rtol=0)
        torch.testing.assert_close(record.energy, torch.zeros(3, dtype=F64), atol=0, rtol=0)
    torch.testing.assert_close(result.actions, point.expand(3, 2, 3), atol=1e-10, rtol=0)
    expected = (point**2).sum() / (2 * 0.1**2)
    torch.testing.assert_close(result.term_energies["attractor"], expected.expand(3))


def test_point_mass_guided_sample_ends_one_clipped_step_from_the_point() -> None:
    """Identity Jacobian: Ã = μ always, so g = clip(λ(μ − x*)/σ²) and the last step ends at μ − δ g.

    Through the policy ∂Ã/∂A = I − (1 − τ)I/(1 − τ) = 0: the guidance has no effect at all.
    """
    point = torch.tensor([[0.3, -0.2, 0.9], [1.0, 0.5, -0.4]], dtype=F64)
    target = torch.tensor([0.5, 0.5, 0.5], dtype=F64)
    policy = PointMassPolicy(point)
    noise = torch.randn(3, 2, 3, generator=seeded(4), dtype=F64)
    guidance = attractor_guidance(target, weight=2.0, sigma=0.2)
    steps, alpha = 8, 1.5
    identity = SamplerSettings(steps=steps, init_selection=False, clip=alpha)
    result = sample(policy, PointDecoder(), guidance, None, 3, identity, noise=noise)
    g = norm_clip(attractor_gradient(point, target, 2.0, 0.2)[None], alpha)
    assert g.norm() == pytest.approx(alpha)  # the clip is active in this case
    torch.testing.assert_close(
        result.actions, (point - g / steps).expand(3, 2, 3), atol=1e-10, rtol=0
    )

    through = SamplerSettings(steps=steps, init_selection=False, clip=alpha, jacobian="policy")
    result = sample(policy, PointDecoder(), guidance, None, 3, through, noise=noise)
    torch.testing.assert_close(result.actions, point.expand(3, 2, 3), atol=1e-10, rtol=0)


# ---------------------------------------------------------------------------------------------
# 2. A two-mode Gaussian mixture with its exact field


def test_mixture_velocity_matches_the_score_identity() -> None:
    """The closed-form field agrees with v = (x + (1 − τ)∇log p_τ(x)) / τ (Tweedie on A⁰).

    E[A⁰ | x] = −(1 − τ)∇log p_τ(x) and x = τE[A¹|x] + (1 − τ)E[A⁰|x] give
    v = E[A¹ − A⁰ | x] = (x − E[A⁰|x]) / τ; p_τ is the mixture Σ π_k N(τμ_k, σ_τ² I).
    """
    means = torch.randn(3, 2, 3, generator=seeded(5), dtype=F64) * 2.0
    weights = torch.tensor([0.2, 0.5, 0.3], dtype=F64)
    std = 0.3
    x = torch.randn(6, 2, 3, generator=seeded(6), dtype=F64) * 1.5
    for tau in (0.05, 0.3, 0.5, 0.8, 0.99, 1.0):
        variance = tau**2 * std**2 + (1.0 - tau) ** 2
        leaf = x.clone().requires_grad_(True)
        squared = ((leaf[:, None] - tau * means[None]) ** 2).sum((2, 3))
        dims = means[0].numel()
        log_p = torch.logsumexp(
            torch.log(weights)[None]
            - 0.5 * squared / variance
            - 0.5 * dims * math.log(2 * math.pi * variance),
            dim=1,
        )
        (score,) = torch.autograd.grad(log_p.sum(), leaf)
        expected = (x + (1.0 - tau) * score) / tau
        got = mixture_velocity(x, torch.full((6,), tau, dtype=F64), means, weights, std)
        torch.testing.assert_close(got, expected, atol=1e-10, rtol=1e-10)


def test_unguided_mixture_samples_split_evenly_and_land_on_the_components() -> None:
    """Unguided samples of two equal, well separated modes split 50/50 within a binomial band,
    and each mode's samples have mean ≈ μ_k and spread ≈ s."""
    count = 400
    result = sample(
        two_mode_policy(),
        PointDecoder(),
        None,
        None,
        count,
        SamplerSettings(steps=50),
        generator=seeded(0),
        dtype=F64,
    )
    x = result.actions[:, 0]
    positive = x[:, 0] > 0
    fraction = positive.double().mean().item()
    assert abs(fraction - 0.5) <= 3.0 * math.sqrt(0.25 / count)
    for mask, mean in ((positive, MIXTURE_MEANS[0, 0]), (~positive, MIXTURE_MEANS[1, 0])):
        torch.testing.assert_close(x[mask].mean(0), mean, atol=0.03, rtol=0)
        spread = x[mask].std(0)
        assert bool(((spread > 0.8 * MIXTURE_STD) & (spread < 1.2 * MIXTURE_STD)).all()), spread


def attracted_fraction_and_energy(weight: float | None) -> tuple[float, float]:
    """Share of 400 samples in the attracted mode (x₀ > 0) and their mean unweighted energy."""
    energy = AttractorEnergy(MODE, sigma=0.5)
    guidance = None if weight is None else Guidance([Term("attractor", weight, energy)])
    settings = SamplerSettings(steps=20, init_selection=False, clip=10.0)
    result = sample(
        two_mode_policy(),
        PointDecoder(),
        guidance,
        None,
        400,
        settings,
        generator=seeded(0),
        dtype=F64,
    )
    actions = result.actions
    mean_energy = energy(PointDecoder()(actions)).mean().item()
    if guidance is not None:
        assert result.term_energies["attractor"].mean().item() == pytest.approx(mean_energy)
    return (actions[:, 0, 0] > 0).double().mean().item(), mean_energy


def test_raising_the_attractor_weight_moves_samples_into_its_mode() -> None:
    """Raising λ moves the share of samples in the attracted mode monotonically towards 1
    (≥ 0.95 at the largest λ) and lowers the mean attractor energy."""
    weights = [None, 0.1, 0.3, 1.0, 3.0]  # None: unguided
    outcomes = [attracted_fraction_and_energy(w) for w in weights]
    fractions = [fraction for fraction, _ in outcomes]
    energies = [energy for _, energy in outcomes]
    assert all(b >= a for a, b in pairwise(fractions)), fractions
    assert fractions[-1] >= 0.95, fractions
    assert fractions[0] <= 0.6, fractions
    assert all(b < a for a, b in pairwise(energies)), energies


def test_initial_noise_selection_alone_prefers_the_attracted_mode() -> None:
    """With guidance only in the selection (denoise_guidance off), N = 8 candidates per chunk put
    far more than half of the samples in the attracted mode, and more than N = 2 does."""
    guidance = attractor_guidance(MODE, weight=1.0, sigma=0.5)

    def fraction(candidates: int) -> float:
        settings = SamplerSettings(steps=20, init_candidates=candidates, denoise_guidance=False)
        result = sample(
            two_mode_policy(),
            PointDecoder(),
            guidance,
            None,
            400,
            settings,
            generator=seeded(0),
            dtype=F64,
        )
        return (result.actions[:, 0, 0] > 0).double().mean().item()

    few, many = fraction(2), fraction(8)
    assert many >= 0.95
    assert many > few > 0.6


# ---------------------------------------------------------------------------------------------
# 4. Initial-noise selection


def test_selection_keeps_the_candidate_with_the_lowest_energy() -> None:
    """Given candidates (B, N, H, D): init_energies are each candidate's energy after init_steps
    (analytic for a constant velocity), the chosen noise is candidates[b, argmin] and its energy is
    the minimum, never above any other candidate."""
    c = torch.tensor([[0.2, -0.1, 0.3], [0.0, 0.4, -0.2]], dtype=F64)
    target = torch.tensor([0.5, 0.0, 0.5], dtype=F64)
    policy = ConstantVelocityPolicy(c)
    candidates = torch.randn(6, 5, 2, 3, generator=seeded(7), dtype=F64)
    settings = SamplerSettings(steps=4, init_candidates=5, init_steps=3)
    guidance = attractor_guidance(target, weight=1.0, sigma=0.5)
    result = sample(policy, PointDecoder(), guidance, None, 6, settings, noise=candidates)

    assert result.init_energies is not None
    expected = ((candidates + c - target) ** 2).sum((-1, -2)) / (2 * 0.5**2)
    torch.testing.assert_close(result.init_energies, expected, atol=1e-10, rtol=1e-10)
    best = expected.argmin(dim=1)
    assert len(set(best.tolist())) > 1  # the choice is not always the same index
    torch.testing.assert_close(result.noise, candidates[torch.arange(6), best], atol=0, rtol=0)
    chosen = result.init_energies[torch.arange(6), best]
    torch.testing.assert_close(chosen, result.init_energies.min(dim=1).values, atol=0, rtol=0)
    assert bool((chosen[:, None] <= result.init_energies).all())


def test_drawn_candidates_report_their_energies() -> None:
    """Without given noise, N = settings.init_candidates candidates are drawn; the chosen noise's
    energy after init_steps is the row minimum of init_energies."""
    c = torch.tensor([[0.2, -0.1, 0.3]], dtype=F64)
    target = torch.tensor([0.5, 0.0, 0.5], dtype=F64)
    policy = ConstantVelocityPolicy(c)
    settings = SamplerSettings(steps=3, init_candidates=7, init_steps=2)
    guidance = attractor_guidance(target, weight=1.0, sigma=0.5)
    result = sample(
        policy, PointDecoder(), guidance, None, 10, settings, generator=seeded(8), dtype=F64
    )
    assert result.init_energies is not None and result.init_energies.shape == (10, 7)
    chosen = ((result.noise + c - target) ** 2).sum((-1, -2)) / (2 * 0.5**2)
    torch.testing.assert_close(
        chosen, result.init_energies.min(dim=1).values, atol=1e-10, rtol=1e-10
    )
    assert bool((result.init_energies.max(dim=1).values > chosen).all())


class NanForNegativeX:
    """Attractor energy, but NaN for chunks whose first waypoint has x < 0."""

    def __init__(self, target: Tensor) -> None:
        self.attractor = AttractorEnergy(target, sigma=0.5)

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        energy = self.attractor(trajectory)
        return torch.where(
            trajectory.ee_pos[:, 0, 0] < 0, torch.full_like(energy, math.nan), energy
        )


def test_selection_never_keeps_a_candidate_with_a_nan_energy() -> None:
    """A candidate whose energy is NaN counts as worst: the finite minimum is chosen instead."""
    target = torch.tensor([0.0, 0.0, 0.0], dtype=F64)
    policy = ConstantVelocityPolicy(torch.zeros(1, 3, dtype=F64))
    # Candidate 0 lies nearest the target but reads NaN (x < 0); candidate 2 is the finite best.
    candidates = torch.tensor(
        [[[[-0.01, 0.0, 0.0]], [[2.0, 0.0, 0.0]], [[0.5, 0.0, 0.0]], [[1.0, 1.0, 0.0]]]], dtype=F64
    )
    guidance = Guidance([Term("guarded", 1.0, NanForNegativeX(target))])
    settings = SamplerSettings(steps=2, init_candidates=4, denoise_guidance=False)
    result = sample(policy, PointDecoder(), guidance, None, 1, settings, noise=candidates)
    torch.testing.assert_close(result.noise, candidates[:, 2], atol=0, rtol=0)
    assert result.init_energies is not None
    assert not bool(torch.isnan(result.init_energies).any())
    assert result.init_energies[0, 0].item() == math.inf


def _euler(policy: FlowPolicy, x: Tensor, steps: int) -> Tensor:
    """An unguided Euler integration written out here, apart from the sampler's."""
    for k in range(steps):
        tau = torch.full((x.shape[0],), k / steps, dtype=x.dtype)
        x = x + policy.velocity(x, tau, None) / steps
    return x


def test_the_default_selection_is_the_papers_two_step_one_bit_for_bit() -> None:
    """With the default settings (no look-ahead) the candidates are scored after init_steps
    steps and the guided pass starts from the argmin: the same bits as that rule run by hand."""
    policy = two_mode_policy(steps=6)
    guidance = attractor_guidance((1.2, 0.3, 0.1), weight=1.0, sigma=0.5)
    candidates = torch.randn(3, 5, 1, 3, generator=seeded(11), dtype=F64)
    settings = SamplerSettings(steps=6, init_candidates=5)
    assert settings.init_lookahead is False
    result = sample(policy, PointDecoder(), guidance, None, 3, settings, noise=candidates)
    flat = _euler(policy, candidates.reshape(15, 1, 3), settings.init_steps)
    energies = guidance(PointDecoder()(flat)).total.reshape(3, 5)
    assert result.init_energies is not None
    assert torch.equal(result.init_energies, energies)
    chosen = candidates[torch.arange(3), energies.argmin(1)]
    assert torch.equal(result.noise, chosen)
    again = sample(policy, PointDecoder(), guidance, None, 3,
                   SamplerSettings(steps=6, init_selection=False), noise=chosen)  # fmt: skip
    assert torch.equal(result.actions, again.actions)


def test_a_lookahead_scores_the_fully_denoised_candidates() -> None:
    """With init_lookahead the candidates are denoised in `steps` steps (not init_steps) and the
    given lookahead's energies choose the noise; a lookahead is refused without the setting, and
    one that returns the wrong shape is refused."""
    policy = two_mode_policy(steps=8)
    guidance = attractor_guidance((1.5, 0.0, 0.0), weight=1.0)
    candidates = torch.randn(2, 6, 1, 3, generator=seeded(12), dtype=F64)
    seen: list[Tensor] = []

    def leftmost(clean: Tensor) -> Tensor:  # prefers the mode the attractor is not at
        seen.append(clean)
        return clean[:, 0, 0]

    settings = SamplerSettings(steps=8, init_candidates=6, init_steps=2, init_lookahead=True)
    result = sample(policy, PointDecoder(), guidance, None, 2, settings, noise=candidates,
                    lookahead=leftmost)  # fmt: skip
    full = _euler(policy, candidates.reshape(12, 1, 3), 8)
    torch.testing.assert_close(seen[0], full, atol=1e-12, rtol=0)
    assert not torch.allclose(full, _euler(policy, candidates.reshape(12, 1, 3), 2), atol=1e-3)
    best = full[:, 0, 0].reshape(2, 6).argmin(1)
    assert torch.equal(result.noise, candidates[torch.arange(2), best])
    assert result.timings["lookahead"] >= 0.0
    with pytest.raises(ValueError, match="init_lookahead is off"):
        sample(policy, PointDecoder(), guidance, None, 2, SamplerSettings(steps=8),
               noise=candidates, lookahead=leftmost)  # fmt: skip
    with pytest.raises(ValueError, match=r"lookahead returned \(12, 1\)"):
        sample(policy, PointDecoder(), guidance, None, 2, settings, noise=candidates,
               lookahead=lambda clean: clean[:, 0, :1])  # fmt: skip


# ---------------------------------------------------------------------------------------------
# 5. Jacobian through the policy or identity


def test_policy_and_identity_jacobians_both_lower_the_energy_and_differ() -> None:
    """From the same noise, both Jacobian modes end with a lower mean energy than the unguided
    flow of the mixture field, and they give different chunks (the policy VJP is not I)."""
    policy = two_mode_policy(steps=10)
    noise = torch.randn(64, 1, 3, generator=seeded(9), dtype=F64)
    target = (1.5, 0.4, 0.2)
    guidance = attractor_guidance(target, weight=1.0, sigma=0.5)
    energy = AttractorEnergy(target, sigma=0.5)

    def mean_energy(actions: Tensor) -> float:
        return energy(PointDecoder()(actions)).mean().item()

    unguided = sample(
        policy, PointDecoder(), None, None, 64, SamplerSettings(steps=10), noise=noise
    )
    chunks = {}
    for mode in ("identity", "policy"):
        settings = SamplerSettings(steps=10, init_selection=False, jacobian=mode)
        chunks[mode] = sample(
            policy, PointDecoder(), guidance, None, 64, settings, noise=noise
        ).actions
        assert mean_energy(chunks[mode]) < 0.8 * mean_energy(unguided.actions), mode
    assert (chunks["identity"] - chunks["policy"]).abs().max().item() > 1e-3


def test_action_gradient_is_the_policy_vjp_or_the_cartesian_gradient() -> None:
    """The applied gradient (clip inactive) is (I + (1 − τ)∂v/∂A)ᵀ∇L(Ã) with jacobian="policy"
    and ∇L(Ã) with jacobian="identity", at every step."""
    policy = two_mode_policy(steps=5)
    noise = torch.randn(4, 1, 3, generator=seeded(10), dtype=F64)
    target = torch.tensor([1.5, 0.4, 0.2], dtype=F64)
    guidance = attractor_guidance(target, weight=1.0, sigma=0.5)
    for mode in ("identity", "policy"):
        settings = SamplerSettings(steps=5, init_selection=False, clip=1e9, jacobian=mode)
        result = sample(
            policy, PointDecoder(), guidance, None, 4, settings, noise=noise, trace=True
        )
        actions = noise
        for record in result.trace:
            tau = torch.full((4,), record.tau, dtype=F64)

            def tweedie(a: Tensor, tau: Tensor = tau) -> Tensor:
                return a + (1.0 - tau[:, None, None]) * policy.velocity(a, tau, None)

            clean = tweedie(actions)
            torch.testing.assert_close(record.clean, clean, atol=1e-10, rtol=0)
            cartesian = attractor_gradient(clean, target, 1.0, 0.5)
            if mode == "policy":
                leaf = actions.clone().requires_grad_(True)
                (expected,) = torch.autograd.grad(tweedie(leaf), leaf, cartesian)
                assert (expected - cartesian).abs().max().item() > 1e-3  # the VJP matters here
            else:
                expected = cartesian
            torch.testing.assert_close(record.action_gradient, expected, atol=1e-9, rtol=1e-9)
            actions = actions + (policy.velocity(actions, tau, None) - expected) / 5
        torch.testing.assert_close(result.actions, actions, atol=1e-10, rtol=0)


def test_timings_split_policy_and_guidance_time() -> None:
    """Unguided sampling spends nothing on guidance; guided sampling reports both parts, and a
    slowed-down guidance shows up in the guidance part only."""
    import time as clock

    plain = sample(two_mode_policy(), PointDecoder(), None, None, 8, SamplerSettings(steps=5))
    assert set(plain.timings) == {"policy", "guidance"}
    assert plain.timings["guidance"] == 0.0 and plain.timings["policy"] > 0.0

    class SlowEnergy:
        def __call__(self, trajectory: RobotTrajectory) -> Tensor:
            clock.sleep(0.004)
            return (trajectory.ee_pos**2).sum(dim=(-1, -2))

    guidance = Guidance([Term("slow", 1.0, SlowEnergy())])
    settings = SamplerSettings(steps=5, init_candidates=2, init_steps=1)
    guided = sample(two_mode_policy(), PointDecoder(), guidance, None, 8, settings)
    # 5 guided steps + 1 selection evaluation sleep 4 ms each (the final energy is outside).
    assert guided.timings["guidance"] >= 6 * 4.0
    assert guided.timings["policy"] < guided.timings["guidance"]
