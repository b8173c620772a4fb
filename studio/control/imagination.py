"""The base policy rolled out in imagination, and the guidance energy of where it leads.

What both look-aheads share (studio.control.mode_choice picks a mode-conditioned policy's mode,
studio.control.noise_choice an unconditioned policy's initial noise): rows of the policy run batched
for a few chunks, each chunk's next observation read off it without a simulator
(studio.policies.observation.imagined: joints and finger at the last executed target, the grasp
frame by forward kinematics, its velocity from the last two executed targets, the objects where
they are), and every imagined chunk scored by a guidance.

Rows come in groups of `samples` rollouts: row g·S + k is the k-th rollout of group g (a mode,
or an initial-noise candidate), and the k-th rollouts of every group share their noise (common
random numbers), so groups differ by what they are, not by the draw.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from energies import JointPositionDecoder, Panda
from energies.decoders import Unnormalizer
from energies.guidance import Guidance
from energies.sampler import integrate
from studio.policies.network import BasePolicy
from studio.policies.observation import OBSERVATION_DIM, imagined
from studio.sim.world import CONTROL_HZ


@dataclass(frozen=True)
class Imagined:
    """One look-ahead as it chose: the imagined chunks it scored and each group's energy, kept so
    that what the studio draws is what chose (studio.app.lookahead_view), not a second rollout."""

    chunks: Tensor  # (chunks, G·S, H, 8) robot units, rows grouped as imagined_rollout's
    energies: Tensor  # (G,) each group's look-ahead energy (rollout_energies)
    samples: int  # S, the rollouts per group
    execute: int  # actions of each imagined chunk that ran before the next one


def imaginable(policy: object) -> bool:
    """Whether the next observation of `policy` can be imagined from a chunk: a base policy,
    whose observation is proprioception and object poses (not a VLA's camera images)."""
    return isinstance(policy, BasePolicy) and policy.observation_mean.shape[0] == OBSERVATION_DIM


def next_observation(raw: Tensor, chunk: Tensor, robot: Panda, execute: int) -> Tensor:
    """Raw observations (R, O) after `execute` targets of chunks (R, H, 8) in robot units ran."""
    last = chunk[:, execute - 2 : execute]  # the last two executed targets
    with torch.no_grad():
        ee = robot.forward(last[..., :7].reshape(-1, 7)).ee_pos.reshape(len(raw), 2, 3)
    velocity = (ee[:, 1] - ee[:, 0]) * CONTROL_HZ
    return imagined(raw, last[:, 1, :7], last[:, 1, 7], ee[:, 1], velocity)


def imagined_rollout(
    policy: BasePolicy,
    robot: Panda,
    raw: Tensor,
    inputs: Callable[[Tensor], Tensor],
    generator: torch.Generator,
    samples: int,
    chunks: int,
    execute: int,
    first: Tensor | None = None,
) -> Tensor:
    """Imagined chunks (chunks, R, H, 8) in robot units from raw observations (R, O).

    inputs: raw observations -> the network's inputs (a mode told, or the plain normalisation).
    samples: S, the rollouts per group (R = G·S); each chunk's noise is S draws repeated G times.
    first: the first chunks (R, H, D) in model space, already denoised (no noise drawn for them);
    None: the first chunk is denoised from noise like the others."""
    spec = policy.spec
    groups = len(raw) // samples
    out = []
    for k in range(chunks):
        if k == 0 and first is not None:
            clean = first
        else:
            noise = torch.randn((samples, spec.horizon, spec.action_dim), generator=generator)
            noise = noise.to(raw.device).repeat(groups, 1, 1)  # the same for every group
            clean = integrate(policy, noise, spec.default_steps, inputs(raw))
        chunk = clean * policy.action_std + policy.action_mean + raw[:, None, :8]
        out.append(chunk)
        raw = next_observation(raw, chunk, robot, execute)
    return torch.stack(out)


def rollout_energies(chunks: Tensor, robot: Panda, guidance: Guidance, samples: int = 1) -> Tensor:
    """(chunks, G·S, H, 8) robot-unit chunks -> (G,) each group's guidance energy summed over
    the chunks and averaged over its S = `samples` rollouts (NaN counts as +inf)."""
    count, rows, horizon, dim = chunks.shape
    decoder = JointPositionDecoder(robot, Unnormalizer("mean_std", [0.0] * dim, [1.0] * dim))
    with torch.no_grad():
        value = guidance(decoder(chunks.reshape(count * rows, horizon, dim).to(robot.dtype)))
    energy = torch.nan_to_num(value.total, nan=float("inf")).reshape(count, rows)
    return energy.sum(0).reshape(-1, samples).mean(1)
