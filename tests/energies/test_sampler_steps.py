"""The guided flow sampler: clipping, determinism and batching, the trace, and validation
(policies and decoder in flow_fixtures)."""

from __future__ import annotations

from itertools import pairwise
from typing import Any

import pytest
import torch
from flow_fixtures import (
    F64,
    MODE,
    BrokenPolicy,
    ConstantVelocityPolicy,
    PointDecoder,
    ZeroVelocityPolicy,
    attractor_gradient,
    attractor_guidance,
    norm_clip,
    seeded,
    two_mode_policy,
)
from torch import Tensor

from energies import (
    AttractorEnergy,
    Guidance,
    RobotTrajectory,
    SamplerSettings,
    Term,
    sample,
)
from energies.sampler import clip_gradient

# ---------------------------------------------------------------------------------------------
# 6. Gradient clipping


def test_norm_clip_rescales_each_chunk_independently() -> None:
    """Chunk scope: a chunk above α ends with norm exactly α in the same direction; a chunk below α
    and a zero chunk are unchanged."""
    direction = torch.randn(2, 3, generator=seeded(11), dtype=F64)
    direction = direction / direction.norm()
    g = torch.stack(
        [5.0 * direction, 0.4 * direction, torch.zeros(2, 3, dtype=F64), -2.0 * direction]
    )
    clipped = clip_gradient(g, 1.0, "chunk")
    norms = clipped.flatten(1).norm(dim=1)
    torch.testing.assert_close(
        norms, torch.tensor([1.0, 0.4, 0.0, 1.0], dtype=F64), atol=1e-12, rtol=0
    )
    torch.testing.assert_close(clipped[0], direction, atol=1e-12, rtol=0)
    torch.testing.assert_close(clipped[1], g[1], atol=0, rtol=0)
    torch.testing.assert_close(clipped[2], g[2], atol=0, rtol=0)
    torch.testing.assert_close(clipped[3], -direction, atol=1e-12, rtol=0)


def test_value_clip_clamps_each_entry() -> None:
    """Entry scope clamps every entry to [−α, α] and leaves entries inside alone."""
    g = torch.tensor([[[3.0, -0.2, 0.5], [-7.0, 0.3, 0.3]]], dtype=F64)
    expected = torch.tensor([[[0.5, -0.2, 0.5], [-0.5, 0.3, 0.3]]], dtype=F64)
    torch.testing.assert_close(clip_gradient(g, 0.5, "entry"), expected, atol=0, rtol=0)


@pytest.mark.parametrize("mode", ["chunk", "waypoint", "entry"])
def test_clip_zeroes_non_finite_entries(mode: str) -> None:
    """NaN and ±Inf entries become 0 before clipping; the finite entries are clipped as usual."""
    g = torch.tensor([[[float("nan"), 0.3, 0.4]], [[float("inf"), float("-inf"), 0.1]]], dtype=F64)
    clipped = clip_gradient(g, 10.0, mode)  # type: ignore[arg-type]
    expected = torch.tensor([[[0.0, 0.3, 0.4]], [[0.0, 0.0, 0.1]]], dtype=F64)
    torch.testing.assert_close(clipped, expected, atol=0, rtol=0)


@pytest.mark.parametrize("mode", ["chunk", "entry"])
def test_huge_weight_far_attractor_moves_each_step_by_delta_times_clip(mode: str) -> None:
    """λ = 1e6 and a target 100 m away: actions stay finite and, with v = 0, every step is exactly
    A_{k+1} − A_k = −δ clip(g_k) with g_k = λ(A_k − x*)/σ² (‖step‖ = δα in norm mode, every
    entry ±δα in value mode)."""
    steps, alpha = 6, 0.5
    target = torch.tensor([100.0, -100.0, 100.0])
    noise = torch.randn(3, 4, 3, generator=seeded(12))
    settings = SamplerSettings(steps=steps, init_selection=False, clip=alpha, clip_scope=mode)  # type: ignore[arg-type]
    guidance = attractor_guidance(target, weight=1e6, sigma=0.1)
    policy = ZeroVelocityPolicy(4)
    result = sample(policy, PointDecoder(), guidance, None, 3, settings, noise=noise, trace=True)
    assert bool(torch.isfinite(result.actions).all())
    history = [record.clean for record in result.trace] + [result.actions]
    torch.testing.assert_close(history[0], noise, atol=0, rtol=0)
    for before, after in pairwise(history):
        g = attractor_gradient(before.double(), target.double(), 1e6, 0.1)
        clipped = norm_clip(g, alpha) if mode == "chunk" else g.clamp(-alpha, alpha)
        torch.testing.assert_close(
            (after - before).double(), -clipped / steps, atol=1e-5, rtol=1e-4
        )
        change = (after - before).double()
        if mode == "chunk":
            torch.testing.assert_close(
                change.flatten(1).norm(dim=1),
                torch.full((3,), alpha / steps, dtype=F64),
                atol=1e-6,
                rtol=0,
            )
        else:
            torch.testing.assert_close(
                change.abs(), torch.full_like(change, alpha / steps), atol=1e-6, rtol=0
            )


# ---------------------------------------------------------------------------------------------
# 7. Determinism and batching


def test_same_seed_same_chunks_other_seed_other_chunks() -> None:
    """A seeded generator makes sampling (with selection and guidance) reproducible bit for bit."""
    policy = two_mode_policy(steps=6)
    guidance = attractor_guidance(MODE, weight=1.0, sigma=0.5)
    settings = SamplerSettings(steps=6, init_candidates=4)

    def draw(seed: int) -> Tensor:
        return sample(
            policy, PointDecoder(), guidance, None, 8, settings, generator=seeded(seed)
        ).actions

    first, again, other = draw(21), draw(21), draw(22)
    torch.testing.assert_close(first, again, atol=0, rtol=0)
    assert (first - other).abs().max().item() > 1e-2


@pytest.mark.parametrize("select", [False, True])
def test_a_batch_equals_each_chunk_sampled_alone(select: bool) -> None:
    """B chunks in one call evolve as each chunk alone from its own noise (no mixing across the
    batch in selection, Tweedie, gradient or clip)."""
    policy = two_mode_policy(steps=8)
    guidance = attractor_guidance((1.5, 0.4, 0.2), weight=3.0, sigma=0.5)
    settings = SamplerSettings(steps=8, init_selection=select, init_candidates=4, clip=0.5)
    shape = (5, 4, 1, 3) if select else (5, 1, 3)
    noise = torch.randn(*shape, generator=seeded(13), dtype=F64)
    together = sample(policy, PointDecoder(), guidance, None, 5, settings, noise=noise)
    for b in range(5):
        alone = sample(policy, PointDecoder(), guidance, None, 1, settings, noise=noise[b : b + 1])
        torch.testing.assert_close(alone.actions[0], together.actions[b], atol=1e-12, rtol=0)
        torch.testing.assert_close(alone.noise[0], together.noise[b], atol=0, rtol=0)


def test_guidance_with_both_switches_off_is_the_plain_sampler() -> None:
    """init_selection and denoise_guidance both off: the chunks equal the unguided ones exactly,
    and the guidance energy of those chunks is still reported."""
    policy = two_mode_policy(steps=6)
    target = torch.tensor(MODE, dtype=F64)
    guidance = attractor_guidance(target, weight=5.0, sigma=0.5)
    noise = torch.randn(6, 1, 3, generator=seeded(18), dtype=F64)
    plain = sample(policy, PointDecoder(), None, None, 6, SamplerSettings(steps=6), noise=noise)
    off = SamplerSettings(steps=6, init_selection=False, denoise_guidance=False)
    switched_off = sample(policy, PointDecoder(), guidance, None, 6, off, noise=noise)
    torch.testing.assert_close(switched_off.actions, plain.actions, atol=0, rtol=0)
    expected = 5.0 * ((plain.actions - target) ** 2).sum((-1, -2)) / (2 * 0.5**2)
    torch.testing.assert_close(switched_off.energy, expected, atol=1e-12, rtol=1e-12)


# ---------------------------------------------------------------------------------------------
# 8. Trace


def test_trace_records_every_step_with_analytic_term_gradients() -> None:
    """One StepTrace per step at τ = k/steps; each term's Cartesian gradient is λ(x − x*)/σ² at the
    recorded clean trajectory (zero on the spheres, which the attractor does not read); the
    recorded energies are the weighted sums of the analytic term energies."""
    policy = two_mode_policy(steps=7)
    near, far = torch.tensor([1.5, 0.2, 0.0], dtype=F64), torch.tensor([-1.0, 1.0, 0.5], dtype=F64)
    guidance = Guidance(
        [
            Term("near", 2.0, AttractorEnergy(near, sigma=0.5)),
            Term("far", 0.3, AttractorEnergy(far, sigma=0.8)),
        ]
    )
    settings = SamplerSettings(steps=7, init_selection=False)
    noise = torch.randn(3, 1, 3, generator=seeded(14), dtype=F64)
    result = sample(policy, PointDecoder(), guidance, None, 3, settings, noise=noise, trace=True)
    assert len(result.trace) == 7
    assert [r.tau for r in result.trace] == pytest.approx([k / 7 for k in range(7)])
    for record in result.trace:
        x = record.trajectory.ee_pos
        torch.testing.assert_close(x, record.clean, atol=0, rtol=0)
        terms = {"near": (near, 2.0, 0.5), "far": (far, 0.3, 0.8)}
        total = torch.zeros(3, dtype=F64)
        for name, (target, weight, sigma) in terms.items():
            gradient = record.gradients[name]
            torch.testing.assert_close(
                gradient.ee_pos,
                attractor_gradient(x, target, weight, sigma),
                atol=1e-12,
                rtol=1e-12,
            )
            torch.testing.assert_close(
                gradient.sphere_centres,
                torch.zeros_like(record.trajectory.sphere_centres),
                atol=0,
                rtol=0,
            )
            energy = ((x - target) ** 2).sum((-1, -2)) / (2 * sigma**2)
            torch.testing.assert_close(record.term_energies[name], energy, atol=1e-12, rtol=1e-12)
            total = total + weight * energy
        torch.testing.assert_close(record.energy, total, atol=1e-12, rtol=1e-12)
    final = ((result.actions - near) ** 2).sum((-1, -2)) / (2 * 0.5**2)
    torch.testing.assert_close(result.term_energies["near"], final, atol=1e-12, rtol=1e-12)


class SphereSpring:
    """Σ_{h,s} ‖c_hs − p‖² / 2 on the collision-sphere centres (reads no end-effector position)."""

    def __init__(self, point: Tensor) -> None:
        self.point = point

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        offset = trajectory.sphere_centres - self.point.to(trajectory.sphere_centres.dtype)
        return 0.5 * (offset**2).sum((1, 2, 3))


def test_trace_gradient_on_sphere_centres_is_analytic() -> None:
    """A term on the sphere centres reports λ(c − p) there and zero on the end effector."""
    point = torch.tensor([0.2, -0.3, 0.4], dtype=F64)
    guidance = Guidance([Term("spring", 0.7, SphereSpring(point))])
    settings = SamplerSettings(steps=3, init_selection=False)
    noise = torch.randn(2, 1, 3, generator=seeded(17), dtype=F64)
    result = sample(
        two_mode_policy(3), PointDecoder(), guidance, None, 2, settings, noise=noise, trace=True
    )
    for record in result.trace:
        centres = record.trajectory.sphere_centres
        torch.testing.assert_close(centres[:, :, 0], record.clean, atol=0, rtol=0)
        gradient = record.gradients["spring"]
        torch.testing.assert_close(
            gradient.sphere_centres, 0.7 * (centres - point), atol=1e-12, rtol=0
        )
        torch.testing.assert_close(gradient.ee_pos, torch.zeros_like(record.clean), atol=0, rtol=0)


def test_trace_energies_fall_over_the_steps_for_a_strong_attractor() -> None:
    """With v = 0 every step moves the chunk δα towards the target, so the recorded energy falls
    strictly; with the mixture field the last step's energy is far below the first."""
    target = (0.8, -0.5, 0.3)
    guidance = attractor_guidance(target, weight=50.0, sigma=0.1)
    settings = SamplerSettings(steps=10, init_selection=False, clip=1.0)
    noise = torch.randn(4, 2, 3, generator=seeded(15), dtype=F64) + 3.0
    result = sample(
        ZeroVelocityPolicy(2), PointDecoder(), guidance, None, 4, settings, noise=noise, trace=True
    )
    energies = torch.stack([r.energy for r in result.trace])  # (steps, B)
    assert bool((energies[1:] < energies[:-1]).all()), energies

    strong = attractor_guidance((1.5, 0.3, 0.0), weight=3.0, sigma=0.5)
    settings = SamplerSettings(steps=10, init_selection=False, clip=10.0)
    result = sample(
        two_mode_policy(10),
        PointDecoder(),
        strong,
        None,
        8,
        settings,
        generator=seeded(0),
        dtype=F64,
        trace=True,
    )
    first, last = result.trace[0].energy, result.trace[-1].energy
    assert bool((last < 0.1 * first).all()), (first, last)


def test_unguided_trace_has_zero_energy_and_no_terms() -> None:
    """Without guidance the trace still records τ and Ã, with zero energy and no term entries."""
    c = torch.tensor([[0.5, -1.0, 2.0]], dtype=F64)
    noise = torch.randn(2, 1, 3, generator=seeded(16), dtype=F64)
    result = sample(
        ConstantVelocityPolicy(c),
        PointDecoder(),
        None,
        None,
        2,
        SamplerSettings(steps=4),
        noise=noise,
        trace=True,
    )
    assert [r.tau for r in result.trace] == pytest.approx([0.0, 0.25, 0.5, 0.75])
    for k, record in enumerate(result.trace):
        # A_k = n + k c / 4 and Ã = A_k + (1 − τ_k) c = n + c.
        torch.testing.assert_close(record.clean, noise + c, atol=1e-12, rtol=0)
        torch.testing.assert_close(record.energy, torch.zeros(2, dtype=F64), atol=0, rtol=0)
        assert record.term_energies == {} and record.gradients == {}
        assert k / 4 == pytest.approx(record.tau)
    torch.testing.assert_close(result.energy, torch.zeros(2, dtype=F64), atol=0, rtol=0)


# ---------------------------------------------------------------------------------------------
# 9. Validation


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"steps": 0}, r"steps must be >= 1, got 0"),
        ({"steps": -3}, r"steps must be >= 1, got -3"),
        ({"init_candidates": 0}, r"init_candidates must be >= 1"),
        ({"init_steps": 0}, r"init_steps must be >= 1"),
        ({"clip": 0.0}, r"clip must be > 0, got 0.0"),
        ({"clip": -1.0}, r"clip must be > 0"),
        ({"clip": float("nan")}, r"clip must be > 0"),
        (
            {"clip_scope": "l2"},
            r"clip_scope must be one of \{chunk, waypoint, entry\}, got 'l2'",
        ),
        ({"clip_placement": "each"}, r"clip_placement must be one of \{sum, term\}, got 'each'"),
        ({"jacobian": "full"}, r"jacobian must be one of \{identity, policy\}, got 'full'"),
    ],
)
def test_settings_reject_bad_values(kwargs: dict[str, Any], message: str) -> None:
    """SamplerSettings refuses out-of-range numbers and unknown modes, naming the allowed values."""
    with pytest.raises(ValueError, match=message):
        SamplerSettings(**kwargs)


@pytest.mark.parametrize("guided", [False, True])
@pytest.mark.parametrize(
    ("fault", "message"), [("shape", r"policy\.velocity returned"), ("nan", r"non-finite")]
)
def test_a_bad_policy_velocity_is_refused(fault: str, message: str, guided: bool) -> None:
    """A velocity of the wrong shape or with NaN raises ValueError, guided or not."""
    guidance = attractor_guidance((0.0, 0.0, 0.0), weight=1.0) if guided else None
    with pytest.raises(ValueError, match=message):
        sample(
            BrokenPolicy(fault),
            PointDecoder(),
            guidance,
            None,
            2,
            SamplerSettings(steps=3),
            generator=seeded(0),
        )


def test_noise_of_the_wrong_shape_is_refused() -> None:
    """Noise whose chunk shape differs from the policy spec raises ValueError naming both shapes."""
    policy = ConstantVelocityPolicy(torch.zeros(2, 3))
    with pytest.raises(ValueError, match=r"noise must be \(2, 2, 3\)"):
        sample(policy, PointDecoder(), None, None, 2, SamplerSettings(), noise=torch.zeros(2, 5, 3))
