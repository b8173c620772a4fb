"""Clip forms: scope (chunk, waypoint, entry) × placement (sum, per term), against an exact
reference written out on the Gaussian-mixture flow."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from flow_fixtures import (
    F64,
    MODE,
    GaussianMixturePolicy,
    PointDecoder,
    attractor_gradient,
    mixture_velocity,
    seeded,
    two_mode_policy,
)

from energies import AttractorEnergy, Guidance, SamplerSettings, Term, sample
from energies.sampler import clip_gradient

# Two modes over 2-waypoint chunks, so the chunk and waypoint scopes differ.
MEANS = torch.tensor(
    [[[1.0, 0.0, 0.0], [1.5, 0.2, 0.0]], [[-1.0, 0.0, 0.0], [-1.5, 0.0, 0.3]]], dtype=F64
)
WEIGHTS = torch.tensor([0.5, 0.5], dtype=F64)
STD = 0.2
TARGETS = (torch.tensor([1.2, 0.1, 0.0], dtype=F64), torch.tensor([0.0, 0.5, -0.4], dtype=F64))
LAMBDAS = (2.0, 0.7)
SIGMAS = (0.3, 0.5)


def reference_clip(g: torch.Tensor, alpha: float, scope: str) -> torch.Tensor:
    """The three scopes written out directly, (B, H, D)."""
    if scope == "entry":
        return torch.clamp(g, -alpha, alpha)
    if scope == "waypoint":
        norms = torch.linalg.vector_norm(g, dim=2, keepdim=True)
    else:
        norms = torch.linalg.vector_norm(g.reshape(g.shape[0], -1), dim=1).reshape(-1, 1, 1)
    return torch.where(norms > alpha, g * (alpha / norms), g)


def reference_sample(noise: torch.Tensor, steps: int, alpha: float, scope: str, placement: str):
    """A ← A + δ (v − clip(Σ λ_i ∇L_i)) or A + δ (v − Σ λ_i clip(∇L_i)), identity Jacobian, the
    attractors' gradients in closed form at the Tweedie estimate Ã = A + (1 − τ) v."""
    a = noise.clone()
    for k in range(steps):
        tau = torch.full((a.shape[0],), k / steps, dtype=F64)
        v = mixture_velocity(a, tau, MEANS, WEIGHTS, STD)
        clean = a + (1.0 - k / steps) * v
        grads = [attractor_gradient(clean, t, 1.0, s) for t, s in zip(TARGETS, SIGMAS, strict=True)]
        if placement == "sum":
            applied = reference_clip(
                sum(w * g for w, g in zip(LAMBDAS, grads, strict=True)), alpha, scope
            )
        else:
            applied = sum(
                w * reference_clip(g, alpha, scope) for w, g in zip(LAMBDAS, grads, strict=True)
            )
        a = a + (v - applied) / steps
    return a


def two_attractors() -> Guidance:
    return Guidance(
        [
            Term(f"a{i}", w, AttractorEnergy(t, sigma=s))
            for i, (w, t, s) in enumerate(zip(LAMBDAS, TARGETS, SIGMAS, strict=True))
        ]
    )


@pytest.mark.parametrize("placement", ["sum", "term"])
@pytest.mark.parametrize("scope", ["chunk", "waypoint", "entry"])
def test_sampler_follows_the_exact_reference(scope: str, placement: str) -> None:
    steps, alpha = 12, 0.8
    policy = GaussianMixturePolicy(MEANS, WEIGHTS, STD, steps)
    noise = torch.randn(16, 2, 3, generator=seeded(3), dtype=F64)
    settings = SamplerSettings(
        steps=steps,
        init_selection=False,
        clip=alpha,
        clip_scope=scope,
        clip_placement=placement,  # type: ignore[arg-type]
    )
    got = sample(
        policy, PointDecoder(), two_attractors(), None, 16, settings, noise=noise, dtype=F64
    )
    expected = reference_sample(noise, steps, alpha, scope, placement)
    torch.testing.assert_close(got.actions, expected, atol=1e-10, rtol=0)


def test_the_forms_differ_where_the_clip_binds() -> None:
    """Same noise, α small enough to bind: every scope/placement pair gives another chunk."""
    policy = GaussianMixturePolicy(MEANS, WEIGHTS, STD, 8)
    noise = torch.randn(4, 2, 3, generator=seeded(4), dtype=F64)
    results = []
    for scope in ("chunk", "waypoint", "entry"):
        for placement in ("sum", "term"):
            settings = SamplerSettings(
                steps=8,
                init_selection=False,
                clip=0.5,
                clip_scope=scope,
                clip_placement=placement,  # type: ignore[arg-type]
            )
            results.append(
                sample(
                    policy,
                    PointDecoder(),
                    two_attractors(),
                    None,
                    4,
                    settings,
                    noise=noise,
                    dtype=F64,
                ).actions
            )
    for i in range(len(results)):
        for j in range(i):
            assert float((results[i] - results[j]).abs().max()) > 1e-4


def test_waypoint_scope_clips_each_row_to_alpha() -> None:
    g = torch.tensor([[[3.0, 4.0, 0.0], [0.3, 0.0, 0.4]]], dtype=F64)
    clipped = clip_gradient(g, 1.0, "waypoint")
    expected = torch.tensor([[[0.6, 0.8, 0.0], [0.3, 0.0, 0.4]]], dtype=F64)
    torch.testing.assert_close(clipped, expected, atol=1e-15, rtol=0)


def attracted_fraction(weight: float, placement: str) -> float:
    policy = two_mode_policy(steps=20)
    guidance = Guidance([Term("attractor", weight, AttractorEnergy(MODE, sigma=0.5))])
    settings = SamplerSettings(
        steps=20,
        init_selection=False,
        clip=1.0,
        clip_placement=placement,  # type: ignore[arg-type]
    )
    result = sample(policy, PointDecoder(), guidance, None, 400, settings, seeded(7), dtype=F64)
    return float((result.actions[:, 0, 0] > 0).double().mean())


def test_lambda_still_matters_once_the_clip_binds_only_with_the_per_term_clip() -> None:
    """The two-mode flow, an attractor on one mode, α = 1: clipping the weighted sum makes
    λ = 1 and λ = 3 the same sampler (the clip binds), the paper's λ·clip(∇L) keeps raising the
    attracted fraction with λ."""
    summed = [attracted_fraction(w, "sum") for w in (0.3, 1.0, 3.0)]
    per_term = [attracted_fraction(w, "term") for w in (0.3, 1.0, 3.0)]
    assert summed[1] == summed[2]
    assert per_term[0] < per_term[1] < per_term[2]
    assert per_term[2] > summed[2] + 0.1


@pytest.mark.parametrize("placement", ["sum", "term"])
def test_a_collision_term_over_an_empty_field_traces_zero_gradients(placement: str) -> None:
    """An empty field (no cloud, no repeller) is a constant: the traced sample is the attractor's
    alone and the collision term's arrows are zero, not an autograd error."""
    from energies import CollisionEnergy, UnionField

    policy = GaussianMixturePolicy(MEANS, WEIGHTS, STD, 6)
    noise = torch.randn(3, 2, 3, generator=seeded(5), dtype=F64)
    settings = SamplerSettings(steps=6, init_selection=False, clip_placement=placement)  # type: ignore[arg-type]
    empty = Term("collision", 1.0, CollisionEnergy(UnionField(())))
    attract = Term("a0", LAMBDAS[0], AttractorEnergy(TARGETS[0], sigma=SIGMAS[0]))
    both = sample(
        policy,
        PointDecoder(),
        Guidance([empty, attract]),
        None,
        3,
        settings,
        noise=noise,
        trace=True,
        dtype=F64,
    )
    alone = sample(
        policy, PointDecoder(), Guidance([attract]), None, 3, settings, noise=noise, dtype=F64
    )
    torch.testing.assert_close(both.actions, alone.actions, atol=1e-12, rtol=0)
    assert all(float(s.gradients["collision"].sphere_centres.abs().max()) == 0 for s in both.trace)


@pytest.mark.parametrize("scope", ["chunk", "waypoint", "entry"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_per_term_clip_done_together_is_the_term_by_term_clip_bit_for_bit(scope, dtype):
    """_clipped clips all terms' gradients in one set of operations; each chunk's clip and the
    weighted sum must be the bits of clipping and adding them one term at a time."""
    from energies.sampler import _clipped

    generator = torch.Generator().manual_seed(7)
    for trial in range(60):
        terms, batch, horizon = 1 + trial % 5, 1 + trial % 4, 3 + trial % 14
        grads = [
            torch.randn(batch, horizon, 8, generator=generator, dtype=dtype) * 10.0 ** (k - 2)
            for k in range(terms)
        ]
        if trial % 6 == 0:
            grads[0][0, 0, 0], grads[-1][-1, -1, -1] = float("nan"), float("inf")
        weights = [float(w) for w in 30.0 * torch.rand(terms, generator=generator)]
        settings = SamplerSettings(clip=0.5, clip_scope=scope, clip_placement="term")
        expected = torch.zeros_like(grads[0])
        for weight, own in zip(weights, grads, strict=True):
            expected = expected + weight * clip_gradient(own, 0.5, scope)
        got = _clipped(grads, weights, settings, grads[0])
        assert torch.equal(got, expected) and torch.equal(got.signbit(), expected.signbit())
        assert torch.isfinite(got).all()


def stacked_gradients(trial: int, dtype: torch.dtype, generator: torch.Generator):
    """(T, B, H, D) gradients over eight decades, a zero row every other trial, NaN and -inf
    every fifth, and T weights."""
    terms, batch, horizon = 1 + trial % 4, 1 + trial % 3, 2 + trial % 15
    width = (8, 8, 3, 13)[trial % 4]
    stacked = torch.randn(terms, batch, horizon, width, generator=generator, dtype=dtype)
    stacked *= 10.0 ** torch.randint(-4, 4, (terms, batch, horizon, 1), generator=generator)
    stacked[..., trial % horizon, :] *= trial % 2
    if trial % 5 == 0:
        stacked[0, 0, 0, 1], stacked[-1, -1, -1, 2] = float("nan"), float("-inf")
    return stacked, [float(w) for w in 20.0 * torch.rand(terms, generator=generator)]


@pytest.mark.parametrize("loops", ["c", "numpy"])
@pytest.mark.parametrize("scope", ["waypoint", "entry"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_numpy_clip_of_the_fused_step_is_the_torch_clip(scope, dtype, loops, monkeypatch):
    """_clipped_host (the CPU step's clip, on the stacked NumPy gradients, in C or NumPy)
    against _clipped on the same gradients: equal to rounding, NaN and ±inf zeroed, each
    clipped row within α."""
    from energies import fused_native
    from energies.sampler import _clipped, _clipped_host, clip_gradient_host

    if loops == "numpy":
        monkeypatch.setattr(fused_native, "_LIBRARY", None)
    elif not fused_native.available():
        pytest.skip("the C loops are not built (test_fused_numpy.py says why)")
    generator = torch.Generator().manual_seed(11)
    tolerance = 1e-6 if dtype == torch.float32 else 1e-14
    for trial in range(40):
        stacked, weights = stacked_gradients(trial, dtype, generator)
        settings = SamplerSettings(clip=0.5, clip_scope=scope, clip_placement="term")
        expected = _clipped(list(stacked.unbind(0)), weights, settings, stacked[0])
        got = _clipped_host(stacked.numpy(), weights, settings)
        assert got.dtype == dtype and torch.isfinite(got).all()
        # every clipped entry is at most α: the sum's rounding is relative to α Σ λ
        scale = 0.5 * sum(weights)
        torch.testing.assert_close(got, expected, atol=tolerance * scale, rtol=tolerance)

        own = torch.from_numpy(clip_gradient_host(stacked[0].numpy(), 0.5, scope))
        if trial % 5 == 0:
            assert float(own[0, 0, 1]) == 0.0
        clean = torch.nan_to_num(stacked[0], nan=0.0, posinf=0.0, neginf=0.0)
        torch.testing.assert_close(own, reference_clip(clean, 0.5, scope), atol=0, rtol=tolerance)
        if scope == "waypoint":
            assert float(own.norm(dim=-1).max()) <= 0.5 * (1 + tolerance)
    with pytest.raises(ValueError, match="waypoint or entry"):
        clip_gradient_host(stacked[0].numpy(), 0.5, "chunk")
    chunk = SamplerSettings(clip=0.5, clip_scope="chunk", clip_placement="term")
    with pytest.raises(ValueError, match="waypoint or entry"):  # the sampler clips those in torch
        _clipped_host(stacked.numpy(), weights, chunk)


@pytest.mark.parametrize("scope", ["waypoint", "entry"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_the_c_clip_gives_the_numpy_clips_bits(scope, dtype):
    """fused_kernel.c's clip_sum does sampler.py's NumPy operations in their order: equal bits,
    zeros' signs too, at every row width it takes."""
    from energies import fused_native
    from energies.sampler import _clipped_numpy

    if not fused_native.available():
        pytest.skip("the C loops are not built (test_fused_numpy.py says why)")
    generator = torch.Generator().manual_seed(12)
    settings = SamplerSettings(clip=0.5, clip_scope=scope, clip_placement="term")
    for trial in range(40):
        stacked, weights = stacked_gradients(trial, dtype, generator)
        grads = stacked.numpy()
        expected = _clipped_numpy(grads, weights, settings)
        got = torch.from_numpy(
            fused_native.clip_sum(grads, np.asarray(weights), 0.5, scope == "entry")
        )
        assert torch.equal(got, expected) and torch.equal(got.signbit(), expected.signbit())
    with pytest.raises(RuntimeError, match="refused"):  # wider than the kernel's scratch row
        fused_native.clip_sum(np.zeros((1, 2, 65)), np.ones(1), 0.5, False)
