"""The policy protocol, its spec, and the adapter for the opposite flow-time convention.

The same two-mode Gaussian mixture is written twice, each derived in its own frame: once in ours
(τ = 0 noise, τ = 1 clean, v = dA/dτ) and once the LeRobot/openpi way (t = 1 noise,
x_t = t·noise + (1 − t)·action, v_lib = E[noise − action | x_t]). Through ReversedTimePolicy the
second must sample exactly what the first does.
"""

from __future__ import annotations

from typing import Any

import pytest
import torch
from flow_fixtures import F64, PointDecoder
from torch import Tensor

from energies import (
    AttractorEnergy,
    FlowPolicy,
    Guidance,
    PolicySpec,
    ReversedTimePolicy,
    SamplerSettings,
    Term,
    sample,
)

MEANS = torch.tensor(
    [[(1.5, 0.0, 0.0), (1.2, 0.3, 0.0)], [(-1.5, 0.0, 0.2), (-1.0, -0.2, 0.0)]], dtype=F64
)
WEIGHTS = torch.tensor([0.4, 0.6], dtype=F64)
STD = 0.2
SPEC = PolicySpec(horizon=2, action_dim=3, action_space="joint_position", default_steps=10)


def _mixture_posterior(centred: Tensor, variance: Tensor) -> Tensor:
    """Posterior w_k ∝ π_k exp(−‖centred_k‖² / 2σ²) by logsumexp; centred (B, K, H, D)."""
    log_post = torch.log(WEIGHTS)[None] - 0.5 * (centred**2).sum((2, 3)) / variance.view(-1, 1)
    return torch.exp(log_post - torch.logsumexp(log_post, dim=1, keepdim=True))


def velocity_ours(x: Tensor, tau: Tensor, context: Any) -> Tensor:
    """v(x, τ) = E[A¹ − A⁰ | A^τ = x], A^τ = τA¹ + (1 − τ)A⁰ (our frame)."""
    t = tau.view(-1, 1, 1, 1)
    variance = t**2 * STD**2 + (1 - t) ** 2
    centred = x[:, None] - t * MEANS[None]
    per_component = MEANS[None] + (t * STD**2 - (1 - t)) / variance * centred
    return (_mixture_posterior(centred, variance)[..., None, None] * per_component).sum(1)


def velocity_openpi(x: Tensor, t: Tensor, context: Any) -> Tensor:
    """v_lib(x, t) = E[noise − action | x_t = x], x_t = t·noise + (1 − t)·action.

    Given component k: x_t ~ N((1 − t)μ_k, σ_t² I), σ_t² = t² + (1 − t)²s², and
    Cov(noise − action, x_t) = t − (1 − t)s², so
        v_lib,k = −μ_k + (t − (1 − t)s²) / σ_t² · (x − (1 − t)μ_k).
    """
    t = t.view(-1, 1, 1, 1)
    variance = t**2 + (1 - t) ** 2 * STD**2
    centred = x[:, None] - (1 - t) * MEANS[None]
    per_component = -MEANS[None] + (t - (1 - t) * STD**2) / variance * centred
    return (_mixture_posterior(centred, variance)[..., None, None] * per_component).sum(1)


class OursPolicy:
    spec = SPEC

    def prepare(self, observation: Any) -> Any:
        return observation

    def velocity(self, actions: Tensor, tau: Tensor, context: Any) -> Tensor:
        return velocity_ours(actions, tau, context)


def test_both_policies_satisfy_the_protocol() -> None:
    """A hand-written policy and the adapter are FlowPolicy (runtime_checkable); object() is not."""
    assert isinstance(OursPolicy(), FlowPolicy)
    assert isinstance(ReversedTimePolicy(SPEC, velocity_openpi), FlowPolicy)
    assert not isinstance(object(), FlowPolicy)


def test_adapter_velocity_is_minus_the_library_field_at_one_minus_tau() -> None:
    """v(x, τ) = −v_lib(x, 1 − τ), and the openpi-frame derivation agrees with ours pointwise."""
    adapted = ReversedTimePolicy(SPEC, velocity_openpi)
    x = torch.randn(6, 2, 3, generator=torch.Generator().manual_seed(0), dtype=F64) * 1.5
    for tau in (0.0, 0.1, 0.5, 0.9, 1.0):
        taus = torch.full((6,), tau, dtype=F64)
        expected = -velocity_openpi(x, 1.0 - taus, None)
        torch.testing.assert_close(adapted.velocity(x, taus, None), expected, atol=0, rtol=0)
        torch.testing.assert_close(
            adapted.velocity(x, taus, None), velocity_ours(x, taus, None), atol=1e-12, rtol=0
        )


def test_adapter_at_the_ends_maps_noise_and_clean() -> None:
    """At τ = 0 (t = 1, pure noise) the field is E[A¹] − x; at τ = 1 (t = 0, clean) it is x
    (v_k = μ_k + (x − μ_k)); the adapter gives both from v_lib."""
    adapted = ReversedTimePolicy(SPEC, velocity_openpi)
    x = torch.randn(4, 2, 3, generator=torch.Generator().manual_seed(1), dtype=F64)
    mean = (WEIGHTS[:, None, None] * MEANS).sum(0)
    at_noise = adapted.velocity(x, torch.zeros(4, dtype=F64), None)
    torch.testing.assert_close(at_noise, mean - x, atol=1e-12, rtol=0)
    at_clean = adapted.velocity(x, torch.ones(4, dtype=F64), None)
    torch.testing.assert_close(at_clean, x, atol=1e-12, rtol=0)


@pytest.mark.parametrize(
    "settings",
    [
        None,
        SamplerSettings(steps=10, init_selection=False),
        SamplerSettings(steps=10, init_candidates=4, jacobian="policy"),
        SamplerSettings(steps=7, init_candidates=3, clip=0.3, clip_scope="entry"),
    ],
    ids=["unguided", "guided-identity", "guided-policy-selection", "guided-value-clip"],
)
def test_adapted_openpi_model_samples_the_same_chunks(settings: SamplerSettings | None) -> None:
    """For the same noise, ReversedTimePolicy over the openpi-frame model gives our model's chunks
    (atol 1e-10, float64), with and without guidance."""
    guidance = None
    if settings is None:
        settings = SamplerSettings(steps=10)
    else:
        guidance = Guidance([Term("attractor", 2.0, AttractorEnergy((1.2, 0.4, 0.1), sigma=0.3))])
    shape = (9, 4, 2, 3) if settings.init_selection and guidance is not None else (9, 2, 3)
    noise = torch.randn(*shape, generator=torch.Generator().manual_seed(2), dtype=F64)
    ours = sample(OursPolicy(), PointDecoder(), guidance, None, 9, settings, noise=noise)
    adapted = ReversedTimePolicy(SPEC, velocity_openpi)
    theirs = sample(adapted, PointDecoder(), guidance, None, 9, settings, noise=noise)
    torch.testing.assert_close(theirs.actions, ours.actions, atol=1e-10, rtol=0)
    torch.testing.assert_close(theirs.noise, ours.noise, atol=0, rtol=0)
    # Guard against a vacuous pass: the flow really moved the noise.
    assert (ours.actions - ours.noise).abs().max().item() > 0.5


def test_adapter_uses_its_prepare_or_the_identity() -> None:
    """prepare is the identity by default, else the library's set-up, once per observation."""
    calls: list[Any] = []

    def prepare(observation: Any) -> Any:
        calls.append(observation)
        return {"cache": observation * 2}

    assert ReversedTimePolicy(SPEC, velocity_openpi).prepare(5) == 5
    assert ReversedTimePolicy(SPEC, velocity_openpi, prepare).prepare(5) == {"cache": 10}
    assert calls == [5]


def test_adapter_passes_the_context_through() -> None:
    """The context from prepare reaches the library's velocity unchanged."""
    seen: list[Any] = []

    def velocity_lib(x: Tensor, t: Tensor, context: Any) -> Tensor:
        seen.append(context)
        return torch.zeros_like(x)

    adapted = ReversedTimePolicy(SPEC, velocity_lib, lambda o: ("ctx", o))
    context = adapted.prepare(3)
    adapted.velocity(torch.zeros(1, 2, 3), torch.zeros(1), context)
    assert seen == [("ctx", 3)]


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (
            {"action_space": "cartesian"},
            r"action_space must be one of \{joint_position, relative_ee\}, got 'cartesian'",
        ),
        ({"horizon": 0}, r"horizon must be >= 1, got 0"),
        ({"action_dim": 0}, r"action_dim must be >= 1, got 0"),
        ({"default_steps": 0}, r"default_steps must be >= 1, got 0"),
    ],
)
def test_spec_rejects_bad_values(kwargs: dict[str, Any], message: str) -> None:
    """PolicySpec refuses unknown action spaces and non-positive sizes, naming what it allows."""
    values: dict[str, Any] = {"horizon": 2, "action_dim": 3, "action_space": "joint_position"}
    values.update(kwargs)
    with pytest.raises(ValueError, match=message):
        PolicySpec(**values)
