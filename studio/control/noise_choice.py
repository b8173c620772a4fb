"""The noise look-ahead: an unconditioned policy's initial noise chosen by where it leads.

The paper's initial-noise selection scores each of N noises by the energy of a two-step clean
estimate. With the sampler's `init_lookahead` each candidate is denoised fully (the chunk the
policy itself makes from it) and, for a policy whose next observation can be imagined
(studio.control.imagination.imaginable: the base policy), rolled out in imagination for the mode
look-ahead's horizon: `chunks` chunks in all, the candidate's own first, each executing `execute`
actions, then scored as that look-ahead scores a mode (the re-plan's guidance less its `unscored`
terms, summed over the chunks, averaged over `samples` rollouts that share their later noise
across the candidates). The lowest-scoring noise starts the guided denoising. A policy whose
observation cannot be imagined (a VLA through energies.adapters) gets the sampler's chunk-only
score instead.

An unconditioned policy's noise is its mode: a noise that heads for a face, or a cube, keeps the
policy on it in the chunks that follow, which a single chunk's energy cannot see. A
mode-conditioned policy is told its mode, chosen by the mode look-ahead
(studio.control.mode_choice), so this is for the policies that have none. Off by default: with the
bundled policy on the scene families it changed the kept noise at most re-plans yet no rate the
trials can see, at 1.7-3x the time per re-plan (docs/calibration.md).
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor

from energies import Panda
from energies.guidance import Guidance
from energies.sampler import LookaheadScore
from studio.control.imagination import Imagined, imagined_rollout, rollout_energies
from studio.control.mode_choice import LOOKAHEAD, LookaheadSettings
from studio.policies.network import BasePolicy


def noise_lookahead(
    policy: BasePolicy,
    robot: Panda,
    context: Tensor,
    guidance: Guidance,
    generator: torch.Generator,
    settings: LookaheadSettings = LOOKAHEAD,
    seen: Callable[[Imagined], None] | None = None,
) -> LookaheadScore:
    """The sampler's `lookahead` for an unconditioned `policy` at `context` (1, O): the fully
    denoised candidates (N, H, D), in model space, -> each one's look-ahead energy (N,) under
    `guidance` (already without the unscored terms), the later chunks' noise from `generator`.
    `seen` is told each scoring's imagined chunks and energies (the studio draws them)."""
    if policy.conditioned:
        raise ValueError(
            "noise_lookahead is for an unconditioned policy (see studio.control.mode_choice)"
        )

    def score(clean: Tensor) -> Tensor:
        count = settings.samples
        raw = policy.raw_observation(context).expand(len(clean) * count, -1)
        chunks = imagined_rollout(
            policy,
            robot,
            raw,
            policy.observed,
            generator,
            count,
            settings.chunks,
            settings.execute,
            first=clean.repeat_interleave(count, 0),
        )
        energies = rollout_energies(chunks, robot, guidance, count)
        if seen is not None:
            seen(Imagined(chunks, energies, count, settings.execute))
        return energies

    return score
