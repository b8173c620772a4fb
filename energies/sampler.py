"""The guided flow sampler.

Euler integration from τ = 0 (noise) to τ = 1 (clean) in k steps of δ = 1/k. At each step:

    Ã = A + (1 − τ) v(A, τ)                        Tweedie estimate of the clean chunk
    g = ∇_A Σ λ_i L_i(decode(Ã))                   jacobian="policy": through v (full VJP);
                                                   jacobian="identity": ∂Ã/∂A taken as I
    A ← A + δ (v − clip(g, α))

The clip has a scope and a placement. Scope: "chunk" rescales each chunk's gradient (over its
H×D entries) to L2 norm at most α; "waypoint" does that for each action row (over D, as the
paper's reference code does); "entry" clamps every entry to [−α, α]. Placement: "sum" clips the
gradient of the weighted sum, clip(∇ Σ λ_i L_i); "term" clips each term's own gradient before its
weight, Σ λ_i clip(∇L_i), as the paper writes A + δ(v − λ·clip(∇L)), so λ still matters once the
clip binds. Non-finite gradient entries are zeroed first, so a guidance never injects NaN.

Initial-noise selection: N noises per chunk, each denoised without guidance in `init_steps` steps;
the one whose clean chunk has the lowest guidance energy is the start of the guided denoising.

With `init_lookahead` the candidates are denoised fully instead (`steps` unguided steps: the chunk
the policy itself would make from that noise, not a two-step guess at it) and scored by where they
lead: a caller that can imagine the policy's next observation passes `sample(lookahead=...)`, which
rolls each candidate out and returns the energy of the whole imagined rollout (the studio's
studio.control.noise_choice); without one (a VLA whose observation is camera images) the fully
denoised chunk alone is scored. The candidates stay unguided so that their score is the policy's own
behaviour, which the guided pass then bends (docs/calibration.md, the noise look-ahead).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor

from energies import fused_native
from energies.decoders import Decoder
from energies.fused import FusedGuidance, FusedValue, fuse
from energies.guidance import Guidance, GuidanceValue
from energies.policy import FlowPolicy
from energies.terms import registry
from energies.trajectory import RobotTrajectory

ClipScope = Literal["chunk", "waypoint", "entry"]
ClipPlacement = Literal["sum", "term"]
CLIP_SCOPES: tuple[ClipScope, ...] = ("chunk", "waypoint", "entry")
CLIP_PLACEMENTS: tuple[ClipPlacement, ...] = ("sum", "term")
HOST_CLIP_SCOPES: tuple[ClipScope, ...] = ("waypoint", "entry")  # what _clipped_host clips
JacobianMode = Literal["identity", "policy"]
# The candidates' clean chunks (B·N, H, D), in model space, -> (B·N,) the energy of where each
# one leads (a rollout in imagination); see `sample`.
LookaheadScore = Callable[[Tensor], Tensor]


@dataclass(frozen=True)
class SamplerSettings:
    """How a chunk is sampled.

    Args:
        steps: Euler steps of the denoising, noise to clean.
        init_selection: initial-noise selection on (with a guidance).
        init_candidates: N, the noises drawn for the selection.
        init_steps: the unguided steps each candidate is denoised with before it is scored.
        init_lookahead: denoise the candidates fully (`steps`, not `init_steps`) and score the
            imagined rollout from each (`sample`'s lookahead), else the chunk alone; off keeps
            the paper's selection.
        denoise_guidance: every Euler step bent by the guidance gradient.
        score_only: term kinds (energies.terms.registry) whose terms score the choices (the
            initial noise, and the result's energy a caller may choose by) but do not bend the
            denoising: an attractor that ranks an approach above a hover without pulling the
            hand through what stands between it and the target.
        clip, clip_scope, clip_placement: α and how the gradient is clipped (module docstring).
        jacobian: the gradient through the policy's velocity, or ∂Ã/∂A taken as I.
    """

    steps: int = 10
    init_selection: bool = True
    init_candidates: int = 8  # N
    init_steps: int = 2
    denoise_guidance: bool = True
    clip: float = 1.0  # α
    clip_scope: ClipScope = "chunk"
    clip_placement: ClipPlacement = "sum"
    jacobian: JacobianMode = "identity"
    init_lookahead: bool = False
    score_only: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.score_only, tuple) or not all(
            isinstance(n, str) and n for n in self.score_only
        ):
            raise ValueError(
                f"SamplerSettings.score_only must be a tuple of term kinds, got {self.score_only!r}"
            )
        for name in ("steps", "init_candidates", "init_steps"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"SamplerSettings.{name} must be >= 1, got {getattr(self, name)}")
        if not self.clip > 0:
            raise ValueError(f"SamplerSettings.clip must be > 0, got {self.clip}")
        if self.clip_scope not in CLIP_SCOPES:
            raise ValueError(
                "SamplerSettings.clip_scope must be one of {chunk, waypoint, entry}, "
                f"got {self.clip_scope!r}"
            )
        if self.clip_placement not in CLIP_PLACEMENTS:
            raise ValueError(
                "SamplerSettings.clip_placement must be one of {sum, term}, "
                f"got {self.clip_placement!r}"
            )
        if self.jacobian not in ("identity", "policy"):
            raise ValueError(
                "SamplerSettings.jacobian must be one of {identity, policy}, "
                f"got {self.jacobian!r}"
            )


@dataclass(frozen=True)
class CartesianGradient:
    """∇ of one weighted term λ_i L_i at the decoded points (world frame)."""

    ee_pos: Tensor  # (B, H, 3)
    sphere_centres: Tensor  # (B, H, S, 3)


@dataclass(frozen=True)
class StepTrace:
    tau: float
    clean: Tensor  # (B, H, D) Tweedie estimate
    trajectory: RobotTrajectory  # decoded clean estimate (detached)
    energy: Tensor  # (B,) weighted total
    term_energies: dict[str, Tensor]  # name -> (B,) unweighted
    gradients: dict[str, CartesianGradient]  # name -> ∇(λ_i L_i)
    action_gradient: Tensor  # (B, H, D) clipped g as applied


@dataclass(frozen=True)
class SampleResult:
    actions: Tensor  # (B, H, D) clean chunks
    noise: Tensor  # (B, H, D) the noise each chunk started from (after selection)
    energy: Tensor  # (B,) weighted guidance energy of the result (zeros without guidance)
    term_energies: dict[str, Tensor]
    init_energies: Tensor | None = None  # (B, N) candidate energies when selection ran
    trace: list[StepTrace] = field(default_factory=list)
    # Wall time in ms: "policy" (velocity evaluations without gradient) and "guidance" (decoding,
    # energies and the backward pass, which includes the policy's VJP when jacobian="policy").
    timings: dict[str, float] = field(default_factory=dict)


class _Clock:
    """Accumulates wall time per label."""

    def __init__(self) -> None:
        self.ms: dict[str, float] = {"policy": 0.0, "guidance": 0.0}  # others added when used
        self._label = ""
        self._start = 0.0

    def __call__(self, label: str) -> _Clock:
        self._label = label
        return self

    def __enter__(self) -> None:
        self._start = time.perf_counter()

    def __exit__(self, *exc: object) -> None:
        ms = (time.perf_counter() - self._start) * 1e3
        self.ms[self._label] = self.ms.get(self._label, 0.0) + ms


def clip_gradient(g: Tensor, alpha: float, scope: ClipScope) -> Tensor:
    """g (B, H, D): zeroes non-finite entries, then clips per chunk, per waypoint or per entry."""
    g = torch.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
    if scope == "entry":
        return g.clamp(-alpha, alpha)
    if scope == "waypoint":
        norm = g.norm(dim=-1, keepdim=True)
    elif scope == "chunk":
        norm = g.flatten(1).norm(dim=-1).view(-1, *([1] * (g.ndim - 1)))
    else:
        raise ValueError(f"clip scope must be one of {CLIP_SCOPES}, got {scope!r}")
    return g * torch.clamp(alpha / norm.clamp(min=1e-30), max=1.0)


def _row_norms(g: np.ndarray) -> np.ndarray:
    """‖row‖₂ over the last axis (…, 1), summed in the order torch's CPU norm kernel sums a short
    row on AVX2 (32-byte lanes: 8 floats or 4 doubles, each lane in order, then the lanes in
    order), so clip_gradient_host gives clip_gradient's bits there; elsewhere, to rounding."""
    square = g * g
    lanes = min(square.shape[-1], max(1, 32 // square.itemsize))
    partial = [square[..., lane::lanes] for lane in range(lanes)]
    sums = [p[..., 0] for p in partial]
    for lane, p in enumerate(partial):
        for k in range(1, p.shape[-1]):
            sums[lane] = sums[lane] + p[..., k]
    total = sums[0]
    for s in sums[1:]:
        total = total + s
    return np.sqrt(total)[..., None]


def clip_gradient_host(g: np.ndarray, alpha: float, scope: ClipScope) -> np.ndarray:
    """clip_gradient on a NumPy array for the scopes "waypoint" and "entry" (the step's CPU
    path: a dozen operations on a few hundred entries cost ~20 µs each in torch, ~1 µs here)."""
    g = np.nan_to_num(g, nan=0.0, posinf=0.0, neginf=0.0)
    if scope == "entry":
        return np.clip(g, -alpha, alpha)
    if scope != "waypoint":
        raise ValueError(f"clip_gradient_host clips per waypoint or entry, got {scope!r}")
    one = np.ones((), dtype=g.dtype)
    # torch's alpha / t is t.reciprocal() * alpha: the same two roundings
    scale = np.reciprocal(np.maximum(_row_norms(g), g.dtype.type(1e-30))) * g.dtype.type(alpha)
    return g * np.minimum(scale, one)


def _clipped_host(grads: np.ndarray, weights: list[float], settings: SamplerSettings) -> Tensor:
    """_clipped with placement "term" for the terms' gradients stacked (T, B, H, D) as NumPy
    arrays: in C where the fused step's loops are built (fused_kernel.c clip_sum, the NumPy
    code's operations in their order), else in NumPy."""
    if settings.clip_scope not in HOST_CLIP_SCOPES:
        raise ValueError(f"_clipped_host clips per waypoint or entry, got {settings.clip_scope!r}")
    width = grads.shape[-1]
    in_c = fused_native.available() and grads.dtype in (np.float32, np.float64)
    if in_c and grads.flags.c_contiguous and width <= fused_native.MAX_CLIP_WIDTH:
        scale = np.asarray(weights, dtype=np.float64)
        per_entry = settings.clip_scope == "entry"
        return torch.from_numpy(fused_native.clip_sum(grads, scale, settings.clip, per_entry))
    return _clipped_numpy(grads, weights, settings)


def _clipped_numpy(grads: np.ndarray, weights: list[float], settings: SamplerSettings) -> Tensor:
    clipped = clip_gradient_host(grads, settings.clip, settings.clip_scope)
    scale = np.asarray(weights, dtype=clipped.dtype)
    g = np.zeros(grads.shape[1:], dtype=grads.dtype)
    for own, weight in zip(clipped, scale, strict=True):
        g = g + own * weight
    return torch.from_numpy(g)


def _gradient(energy: Tensor, leaf: Tensor, retain: bool) -> Tensor:
    """∇_leaf Σ_b energy_b; zeros where the energy does not depend on the leaf (zero weights)."""
    if not energy.requires_grad:
        return torch.zeros_like(leaf)
    g = torch.autograd.grad(energy.sum(), leaf, allow_unused=True, retain_graph=retain)[0]
    return torch.zeros_like(leaf) if g is None else g


def _clipped(
    grads: list[Tensor], weights: list[float], settings: SamplerSettings, like: Tensor
) -> Tensor:
    """The gradient a step subtracts, from the placement's gradients: clip(g) of the one summed
    gradient (placement "sum", already weighted), else Σ λ_i clip(g_i) over the terms'."""
    if settings.clip_placement == "sum":
        return clip_gradient(grads[0], settings.clip, settings.clip_scope)
    g = torch.zeros_like(like)
    if not grads:
        return g
    # Every term's clip in one set of operations (each chunk's is its own, as one by one: the
    # same bits), then the weighted sum term by term as before.
    stacked = torch.stack(grads)  # (T, B, H, D)
    clipped = clip_gradient(stacked.flatten(0, 1), settings.clip, settings.clip_scope)
    scale = torch.tensor(weights, dtype=clipped.dtype, device=clipped.device)
    for own in (clipped.view_as(stacked) * scale.view(-1, 1, 1, 1)).unbind(0):
        g = g + own
    return g.detach()


def _applied_gradient(
    guidance: Guidance, value: GuidanceValue, leaf: Tensor, settings: SamplerSettings
) -> Tensor:
    """The clipped gradient a step subtracts: clip(∇ Σ λ_i L_i) or Σ λ_i clip(∇L_i)."""
    if settings.clip_placement == "sum":
        return _clipped([_gradient(value.total, leaf, False)], [1.0], settings, leaf)
    active = [t for t in guidance.terms if t.weight != 0.0]
    grads = [
        _gradient(value.terms[term.name], leaf, retain=i < len(active) - 1)
        for i, term in enumerate(active)
    ]
    return _clipped(grads, [t.weight for t in active], settings, leaf)


def _velocity(policy: FlowPolicy, actions: Tensor, tau: float, context: Any) -> Tensor:
    t = torch.full((actions.shape[0],), tau, dtype=actions.dtype, device=actions.device)
    v = policy.velocity(actions, t, context)
    if v.shape != actions.shape:
        raise ValueError(
            f"policy.velocity returned {tuple(v.shape)}, expected {tuple(actions.shape)}"
        )
    if not bool(torch.isfinite(v).all()):
        raise ValueError(f"policy.velocity returned non-finite values at tau={tau:.3f}")
    return v


def integrate(policy: FlowPolicy, noise: Tensor, steps: int, context: Any) -> Tensor:
    """Unguided Euler integration from noise (τ = 0) to a clean chunk (τ = 1)."""
    actions = noise
    with torch.no_grad():
        for k in range(steps):
            actions = actions + _velocity(policy, actions, k / steps, context) / steps
    return actions


def _trace_gradients(
    guidance: Guidance, trajectory: RobotTrajectory
) -> dict[str, CartesianGradient]:
    ee = trajectory.ee_pos.detach().requires_grad_(True)
    centres = trajectory.sphere_centres.detach().requires_grad_(True)
    leaf = RobotTrajectory(
        ee,
        trajectory.ee_rot.detach(),
        centres,
        trajectory.sphere_radii,
        trajectory.gripper.detach(),
    )
    out: dict[str, CartesianGradient] = {}
    for term in guidance.terms:
        with torch.enable_grad():
            value = term.weight * term.energy(leaf).sum()
            # A term that does not depend on the points (an empty field is a constant) has none.
            g_ee, g_c = (
                torch.autograd.grad(value, (ee, centres), allow_unused=True)
                if value.requires_grad
                else (None, None)
            )
        out[term.name] = CartesianGradient(
            torch.zeros_like(ee) if g_ee is None else torch.nan_to_num(g_ee),
            torch.zeros_like(centres) if g_c is None else torch.nan_to_num(g_c),
        )
    return out


def _detached(trajectory: RobotTrajectory) -> RobotTrajectory:
    return RobotTrajectory(
        trajectory.ee_pos.detach(),
        trajectory.ee_rot.detach(),
        trajectory.sphere_centres.detach(),
        trajectory.sphere_radii.detach(),
        trajectory.gripper.detach(),
    )


def _guided_step(
    policy: FlowPolicy,
    decoder: Decoder,
    guidance: Guidance,
    settings: SamplerSettings,
    actions: Tensor,
    tau: float,
    context: Any,
    want_trace: bool,
    clock: _Clock,
) -> tuple[Tensor, StepTrace | None]:
    delta = 1.0 / settings.steps
    with torch.enable_grad():
        if settings.jacobian == "policy":
            with clock("guidance"):  # the forward pass is part of the gradient's graph
                leaf = actions.detach().requires_grad_(True)
                v = _velocity(policy, leaf, tau, context)
                clean = leaf + (1.0 - tau) * v
        else:
            with torch.no_grad(), clock("policy"):
                v = _velocity(policy, actions, tau, context)
            leaf = (actions + (1.0 - tau) * v).detach().requires_grad_(True)
            clean = leaf
        with clock("guidance"):
            trajectory = decoder(clean)
            value = guidance(trajectory)
            g = _applied_gradient(guidance, value, leaf, settings)
    new_actions = (actions + delta * (v.detach() - g)).detach()
    if not want_trace:
        return new_actions, None
    trace = StepTrace(
        tau=tau,
        clean=clean.detach(),
        trajectory=_detached(trajectory),
        energy=value.total.detach(),
        term_energies={k: e.detach() for k, e in value.terms.items()},
        gradients=_trace_gradients(guidance, trajectory),
        action_gradient=g,
    )
    return new_actions, trace


def _fused_trace_gradients(guidance: Guidance, fused: FusedValue) -> dict[str, CartesianGradient]:
    """What _trace_gradients returns, from the fused step's Cartesian derivatives."""
    ee, centres = fused.trajectory.ee_pos, fused.trajectory.sphere_centres
    out: dict[str, CartesianGradient] = {}
    for term in guidance.terms:
        part = fused.cartesian[term.name]
        out[term.name] = CartesianGradient(
            torch.zeros_like(ee)
            if part.ee_pos is None
            else torch.nan_to_num(term.weight * part.ee_pos),
            torch.zeros_like(centres)
            if part.sphere_centres is None
            else torch.nan_to_num(term.weight * part.sphere_centres),
        )
    return out


def _fused_step(
    policy: FlowPolicy,
    fast: FusedGuidance,
    guidance: Guidance,
    settings: SamplerSettings,
    actions: Tensor,
    tau: float,
    context: Any,
    want_trace: bool,
    clock: _Clock,
) -> tuple[Tensor, StepTrace | None]:
    """_guided_step with the energies' gradient in closed form (energies/fused.py); the same
    numbers. With jacobian="policy" that gradient is pulled back through v by one VJP."""
    delta = 1.0 / settings.steps
    through_policy = settings.jacobian == "policy"
    leaf = clean_graph = None
    if through_policy:
        with torch.enable_grad(), clock("guidance"):
            leaf = actions.detach().requires_grad_(True)
            v = _velocity(policy, leaf, tau, context)
            clean_graph = leaf + (1.0 - tau) * v
        clean = clean_graph.detach()
    else:
        with torch.no_grad(), clock("policy"):
            v = _velocity(policy, actions, tau, context)
        clean = actions + (1.0 - tau) * v
    with clock("guidance"):
        with torch.no_grad():
            if settings.clip_placement == "sum":
                weights = {t.name: t.weight for t in guidance.terms}
                fused, total = fast.gradient(clean, weights)
                grads, term_weights = [total], [1.0]
            else:
                active = [t for t in guidance.terms if t.weight != 0.0]
                names, term_weights = [t.name for t in active], [t.weight for t in active]
                on_host = None
                if not through_policy and settings.clip_scope in HOST_CLIP_SCOPES:
                    on_host = fast.host_term_gradients(clean, names, value=want_trace)
                if on_host is not None:  # the clip too on the host, on the arrays as they are
                    value, stacked = on_host
                    g = _clipped_host(stacked, term_weights, settings)
                    new_actions = (actions + delta * (v.detach() - g)).detach()
                    if value is None:  # no trace asked
                        return new_actions, None
                    return new_actions, _fused_trace(guidance, clean, value, g, tau, True)
                fused, grads = fast.term_gradients(clean, names)
        if through_policy:
            assert leaf is not None and clean_graph is not None
            grads = [
                torch.autograd.grad(clean_graph, leaf, own, retain_graph=i < len(grads) - 1)[0]
                for i, own in enumerate(grads)
            ]
        g = _clipped(grads, term_weights, settings, actions).detach()
    new_actions = (actions + delta * (v.detach() - g)).detach()
    return new_actions, _fused_trace(guidance, clean, fused, g, tau, want_trace)


def _fused_trace(
    guidance: Guidance, clean: Tensor, fused: FusedValue, g: Tensor, tau: float, want: bool
) -> StepTrace | None:
    if not want:
        return None
    return StepTrace(
        tau=tau,
        clean=clean,
        trajectory=fused.trajectory,
        energy=fused.value.total,
        term_energies=dict(fused.value.terms),
        gradients=_fused_trace_gradients(guidance, fused),
        action_gradient=g,
    )


def _unguided_trace(
    policy: FlowPolicy,
    decoder: Decoder,
    guidance: Guidance | None,
    actions: Tensor,
    tau: float,
    context: Any,
    steps: int,
) -> tuple[Tensor, StepTrace]:
    with torch.no_grad():
        v = _velocity(policy, actions, tau, context)
        clean = actions + (1.0 - tau) * v
        trajectory = decoder(clean)
        if guidance is None:
            zero = torch.zeros(actions.shape[0], dtype=actions.dtype, device=actions.device)
            energy, terms, grads = zero, {}, {}
        else:
            value = guidance(trajectory)
            energy, terms = value.total, value.terms
            grads = _trace_gradients(guidance, trajectory)
    trace = StepTrace(
        tau, clean, _detached(trajectory), energy, terms, grads, torch.zeros_like(actions)
    )
    return actions + v / steps, trace


def steering(guidance: Guidance, score_only: tuple[str, ...]) -> Guidance:
    """The guidance the denoising follows: the terms of the `score_only` kinds at weight 0."""
    if not score_only:
        return guidance
    quiet = [registry.kind_of_energy(t.energy) in score_only for t in guidance.terms]
    return Guidance(
        [replace(t, weight=0.0) if q else t for t, q in zip(guidance.terms, quiet, strict=True)]
    )


def _select_initial_noise(
    policy: FlowPolicy,
    decoder: Decoder,
    guidance: Guidance,
    settings: SamplerSettings,
    candidates: Tensor,
    context: Any,
    clock: _Clock,
    fast: FusedGuidance | None = None,
    lookahead: LookaheadScore | None = None,
) -> tuple[Tensor, Tensor]:
    """candidates (B, N, H, D) -> chosen noise (B, H, D) and every candidate's energy (B, N)."""
    batch, count = candidates.shape[:2]
    flat = candidates.reshape(batch * count, *candidates.shape[2:])
    steps = settings.steps if settings.init_lookahead else settings.init_steps
    with clock("policy"):
        clean = integrate(policy, flat, steps, context)
    if lookahead is not None:
        with torch.no_grad(), clock("lookahead"):
            energy = lookahead(clean)
        if energy.shape != (batch * count,):
            raise ValueError(
                f"lookahead returned {tuple(energy.shape)}, expected ({batch * count},)"
            )
        energy = energy.reshape(batch, count)
    else:
        with torch.no_grad(), clock("guidance"):
            value = guidance(decoder(clean)) if fast is None else fast.value(clean)
            energy = value.total.reshape(batch, count)
    energy = torch.nan_to_num(energy, nan=float("inf"))
    best = energy.argmin(dim=1)
    return candidates[torch.arange(batch, device=candidates.device), best], energy


def sample(
    policy: FlowPolicy,
    decoder: Decoder,
    guidance: Guidance | None,
    context: Any,
    batch: int,
    settings: SamplerSettings = SamplerSettings(),
    generator: torch.Generator | None = None,
    noise: Tensor | None = None,
    trace: bool = False,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
    fused: bool = True,
    lookahead: LookaheadScore | None = None,
) -> SampleResult:
    """Samples `batch` guided chunks for one observation's `context` (from policy.prepare).

    noise: (B, H, D), or (B, N, H, D) candidates for selection; drawn from `generator` if None.
    With guidance None (or both guidance switches off) this is the plain flow sampler.
    device: where the chunks are computed (the policy, the decoder's robot and the field live
    there); a CPU generator draws the noise on the CPU, so it is the same noise on any device.
    fused: take the guidance gradient in closed form (energies/fused.py) where the decoder and
    every term are covered, else (or with False) by autograd; the two agree to rounding.
    lookahead: with settings.init_lookahead, scores the fully denoised candidates (B·N, H, D) by
    the energy of an imagined rollout from each, (B·N,); None scores each chunk alone.
    """
    spec = policy.spec
    clock = _Clock()
    if noise is not None:
        dtype, device = noise.dtype, noise.device
    fast = fuse(decoder, guidance, dtype, device) if fused else None
    select = guidance is not None and settings.init_selection and settings.init_candidates > 1
    if lookahead is not None and not settings.init_lookahead:
        raise ValueError("sample: a lookahead was given but settings.init_lookahead is off")
    if noise is None:
        count = settings.init_candidates if select else 1
        shape = (batch, count, spec.horizon, spec.action_dim)
        # Drawn where the generator lives, then moved: a CPU generator gives the same noise on
        # every device (a CUDA generator draws on its own device, as before).
        source = device if generator is None else generator.device
        noise = torch.randn(shape, generator=generator, dtype=dtype, device=source).to(device)
        if not select:
            noise = noise[:, 0]
    init_energies = None
    if noise.ndim == 4:
        if select:
            assert guidance is not None
            noise, init_energies = _select_initial_noise(
                policy, decoder, guidance, settings, noise, context, clock, fast, lookahead
            )
        else:
            noise = noise[:, 0]
    if noise.shape != (batch, spec.horizon, spec.action_dim):
        raise ValueError(
            f"noise must be ({batch}, {spec.horizon}, {spec.action_dim}), got {tuple(noise.shape)}"
        )

    guide = guidance is not None and settings.denoise_guidance
    steer = None if guidance is None else steering(guidance, settings.score_only)
    actions = noise
    steps: list[StepTrace] = []
    for k in range(settings.steps):
        tau = k / settings.steps
        if guide and fast is not None:
            assert steer is not None
            actions, record = _fused_step(
                policy, fast, steer, settings, actions, tau, context, trace, clock
            )
            if record is not None:
                steps.append(record)
        elif guide:
            assert steer is not None
            actions, record = _guided_step(
                policy, decoder, steer, settings, actions, tau, context, trace, clock
            )
            if record is not None:
                steps.append(record)
        elif trace:
            actions, record = _unguided_trace(
                policy, decoder, guidance, actions, tau, context, settings.steps
            )
            steps.append(record)
        else:
            with torch.no_grad(), clock("policy"):
                actions = actions + _velocity(policy, actions, tau, context) / settings.steps

    if not bool(torch.isfinite(actions).all()):
        raise ValueError("sampling produced non-finite actions")
    if guidance is None:
        energy = torch.zeros(batch, dtype=actions.dtype, device=actions.device)
        terms: dict[str, Tensor] = {}
    else:
        with torch.no_grad():
            value = guidance(decoder(actions)) if fast is None else fast.value(actions)
        energy, terms = value.total, value.terms
    return SampleResult(actions, noise, energy, terms, init_energies, steps, clock.ms)
