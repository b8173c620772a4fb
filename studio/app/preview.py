"""One preview: guided samples with their per-step trace, and unguided samples from the same noise.

Everything the studio draws comes out of here as numpy arrays, so the GUI thread never touches
torch or the simulator: per denoising step the guided end-effector paths, each term's Cartesian
gradient on the predicted waypoints (collision gradients summed over a waypoint's spheres), the
per-term energies, and at the end the chosen sample (lowest energy) with its joint chunk, every
sample's collision spheres along its path, and, when initial-noise selection ran, each candidate's
clean estimate as selection scored it (with the noise look-ahead, the futures it imagined for the
chosen sample's candidates: lookahead_view.py).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
import torch

from energies import JointPositionDecoder, SamplerSettings, sample
from energies.config import GuidanceConfig, build_field, build_guidance
from energies.robot import Panda
from energies.sampler import integrate
from studio.app.lookahead_view import LookaheadView, noise_view
from studio.control.imagination import Imagined, imaginable
from studio.control.mode_choice import LOOKAHEAD
from studio.control.noise_choice import noise_lookahead


@dataclass
class Preview:
    taus: np.ndarray  # (K,) flow time of each step
    guided_paths: np.ndarray  # (K, B, H, 3) Tweedie estimate's end-effector path per step
    unguided_paths: np.ndarray  # (K, B, H, 3) the same noise, no guidance
    gradients: dict[str, np.ndarray]  # term -> (K, B, H, 3) ∇(λ L) at the waypoints
    energies: dict[str, np.ndarray]  # term -> (K,) unweighted energy L_i of the chosen sample
    weights: dict[str, float]  # term -> λ_i
    final_paths: np.ndarray  # (B, H, 3) clean guided paths
    final_energy: np.ndarray  # (B,) weighted total
    chosen: int  # index of the lowest-energy sample
    chunks: np.ndarray  # (B, H, 8) every guided sample in robot units
    timings: dict[str, float] = field(default_factory=dict)
    final_spheres: np.ndarray | None = None  # (B, H, S, 3) sphere centres along the clean paths
    sphere_radii: np.ndarray | None = None  # (S,)
    sphere_links: tuple[str, ...] | None = None  # (S,) the link each sphere rides on
    # initial-noise selection (None when it did not run): each candidate's clean estimate after
    # init_steps unguided steps (all `steps` with init_lookahead), and its guidance energy (the
    # chunk's alone, or with init_lookahead for a policy whose observation can be imagined, the
    # noise look-ahead's, as the planner scores it); the lowest one started the guided pass
    candidate_paths: np.ndarray | None = None  # (B, N, H, 3)
    candidate_energies: np.ndarray | None = None  # (B, N)
    # the noise look-ahead's candidates of the chosen sample, as it scored them, if it ran
    lookahead: LookaheadView | None = None
    # a mode-conditioned policy's mode (slot, face), chosen as the rollout's first re-plan
    # chooses it (studio.control.planner.GuidedPlanner.next_mode); None for a policy without modes
    mode: tuple[int, int] | None = None
    mode_scores: dict[tuple[int, int], float] | None = None  # each mode's look-ahead energy


def _robot_units(policy: Any, actions: torch.Tensor, context: Any) -> torch.Tensor:
    to_robot = getattr(policy, "to_robot", None)
    return to_robot(actions, context) if to_robot is not None else actions


def decoder_for(policy: Any, robot: Panda, context: Any) -> JointPositionDecoder:
    """Our policies un-normalise relative to the observed pose; a plain one acts in joints."""
    unnormalizer = getattr(policy, "unnormalizer", None)
    return JointPositionDecoder(robot, unnormalizer(context) if unnormalizer else None)


def compute_preview(
    policy: Any,
    robot: Panda,
    context: Any,
    config: GuidanceConfig,
    cloud: np.ndarray | None,
    samples: int,
    field_value: Any = None,
    support_height: float | None = None,
) -> Preview:
    """`field_value`: a field already built from this cloud and config (the studio caches it).
    `support_height`: the table top's z for a support term whose height is null (as the planner).
    Everything runs where `robot` lives (the studio's --device; the policy and `field_value`
    must be there too), from the same CPU-drawn noise on any device; the Preview is NumPy.
    """
    device = robot.device
    start = time.perf_counter()
    if field_value is None:
        obstacles = cloud if cloud is not None and len(cloud) else None
        field_value = build_field(config, obstacles, device=device)
    field_ms = (time.perf_counter() - start) * 1e3
    guidance = build_guidance(config, field_value, support_height)
    decoder = decoder_for(policy, robot, context)
    spec = policy.spec
    generator = torch.Generator().manual_seed(config.seed)
    settings: SamplerSettings = config.sampler
    count = settings.init_candidates if settings.init_selection else 1
    shape = (samples, count, spec.horizon, spec.action_dim)
    noise = torch.randn(shape, generator=generator).to(device)
    imagined: list[Imagined] = []
    rollout = None
    if settings.init_selection and settings.init_lookahead and count > 1:
        if not getattr(policy, "conditioned", False) and imaginable(policy):
            # the planner's noise look-ahead: scored by the guidance less its unscored terms
            judge = build_guidance(
                replace(config, terms=LOOKAHEAD.scored(config.terms)),
                field_value,
                support_height,
            )
            rollout = noise_lookahead(
                policy, robot, context, judge, generator, LOOKAHEAD, imagined.append
            )
    start = time.perf_counter()
    guided = sample(
        policy,
        decoder,
        guidance,
        context,
        samples,
        settings,
        noise=noise,
        trace=True,
        lookahead=rollout,
    )
    plain = sample(
        policy, decoder, None, context, samples, settings, noise=guided.noise, trace=True
    )
    sample_ms = (time.perf_counter() - start) * 1e3
    chosen = int(torch.argmin(guided.energy))
    names = [t.name for t in guidance.terms]
    gradients: dict[str, np.ndarray] = {}
    for name in names:
        per_step = []
        for step in guided.trace:
            g = step.gradients.get(name)
            if g is None:
                per_step.append(np.zeros((samples, spec.horizon, 3)))
                continue
            per_step.append((g.ee_pos + g.sphere_centres.sum(dim=2)).cpu().numpy())
        gradients[name] = np.stack(per_step)
    energies = {
        name: np.array([float(s.term_energies[name][chosen]) for s in guided.trace])
        for name in names
    }
    with torch.no_grad():
        decoded = decoder(guided.actions)
        chunks = _robot_units(policy, guided.actions, context).cpu().numpy()
    candidates = candidate_energies = None
    if guided.init_energies is not None:
        steps = settings.steps if settings.init_lookahead else settings.init_steps
        candidates = _candidate_paths(policy, decoder, noise, steps, context)
        candidate_energies = guided.init_energies.cpu().numpy()
    return Preview(
        weights={t.name: t.weight for t in guidance.terms},
        taus=np.array([s.tau for s in guided.trace]),
        guided_paths=np.stack([s.trajectory.ee_pos.cpu().numpy() for s in guided.trace]),
        unguided_paths=np.stack([s.trajectory.ee_pos.cpu().numpy() for s in plain.trace]),
        gradients=gradients,
        energies=energies,
        final_paths=decoded.ee_pos.cpu().numpy(),
        final_energy=guided.energy.cpu().numpy(),
        chosen=chosen,
        chunks=chunks,
        timings={"field": field_ms, "sampling": sample_ms, **guided.timings},
        final_spheres=decoded.sphere_centres.cpu().numpy(),
        sphere_radii=decoded.sphere_radii.cpu().numpy(),
        sphere_links=tuple(robot.sphere_links),
        candidate_paths=candidates,
        candidate_energies=candidate_energies,
        lookahead=noise_view(imagined[-1], chosen, count, robot) if imagined else None,
    )


def _candidate_paths(
    policy: Any, decoder: JointPositionDecoder, noise: torch.Tensor, steps: int, context: Any
) -> np.ndarray:
    """(B, N, H, 3) the end-effector path of each candidate noise (B, N, H, D) after `steps`
    unguided steps: the clean estimate the sampler's selection stage scores."""
    batch, count = noise.shape[:2]
    clean = integrate(policy, noise.reshape(batch * count, *noise.shape[2:]), steps, context)
    with torch.no_grad():
        paths = decoder(clean).ee_pos
    return paths.reshape(batch, count, *paths.shape[1:]).cpu().numpy()
