"""Behaviour cloning of the base policy with the flow-matching loss (linear path, target A¹ − A⁰).

    A^τ = τ A¹ + (1 − τ) A⁰,  A⁰ ~ N(0, I),  τ ~ U(0, 1),  loss = ‖v_θ(A^τ, τ, o) − (A¹ − A⁰)‖²

in normalised units: observations by their per-dimension mean and std, chunks relative to the
observed (q, finger) and then by the mean and std of those offsets (see BasePolicy).
Either architecture (TrainSettings.architecture: "mlp", the bundled one, or "transformer") trains
on the same data with the same loss, optimiser (AdamW, lr 1e-3, weight decay 1e-4, cosine decay,
gradient-norm clip 1) and batch. With TrainSettings.modes the network also sees each chunk's
episode mode (studio.policies.modes), dropped in a fifth of the samples.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from studio.policies.demos import ChunkDataset
from studio.policies.modes import FACES, FRONT, MODE_DROPOUT, MODE_SIZE, SLOTS, one_hot
from studio.policies.network import (
    ARCHITECTURES,
    PROPRIOCEPTION,
    Architecture,
    BasePolicy,
    ChunkNetwork,
    ShapeOf,
    build_network,
)
from studio.policies.observation import target_first
from studio.policies.yaw_target import YAW_SIZE, yaw_feature

STD_FLOOR = 1e-3  # constant features (flags) keep unit scale instead of dividing by zero


@dataclass(frozen=True)
class TrainSettings:
    iterations: int = 160_000
    batch: int = 256
    learning_rate: float = 1e-3
    seed: int = 0
    architecture: Architecture = "mlp"
    # condition the network on each chunk's episode mode (studio.policies.modes; the data must
    # carry modes)
    modes: bool = False
    # with modes: also move the mode's object into the observation's first place
    # (studio.policies.observation.target_first)
    target_first: bool = False
    # with modes: also give the hand's remaining turn to the mode's grasp yaw
    # (studio.policies.yaw_target)
    yaw_target: bool = False

    def __post_init__(self) -> None:
        if self.target_first and not self.modes:
            raise ValueError("TrainSettings.target_first needs modes=True")
        if self.yaw_target and not self.modes:
            raise ValueError("TrainSettings.yaw_target needs modes=True")
        if self.architecture not in ARCHITECTURES:
            raise ValueError(
                f"TrainSettings.architecture must be one of {{{', '.join(ARCHITECTURES)}}}, "
                f"got {self.architecture!r}"
            )


def flow_matching_loss(
    network: ChunkNetwork,
    clean: torch.Tensor,
    observation: torch.Tensor,
    generator: torch.Generator,
) -> torch.Tensor:
    noise = torch.randn(clean.shape, generator=generator)
    tau = torch.rand(clean.shape[0], generator=generator)
    mixed = tau[:, None, None] * clean + (1.0 - tau[:, None, None]) * noise
    return ((network(mixed, tau, observation) - (clean - noise)) ** 2).mean()


def train(
    data: ChunkDataset,
    settings: TrainSettings = TrainSettings(),
    shape: ShapeOf | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> tuple[BasePolicy, list[float]]:
    """Returns the trained policy and the loss every 100 iterations.

    shape: the network's shape (NetworkShape for "mlp", TransformerShape for "transformer");
    by default the architecture's default widths with the data's H, D and O."""
    torch.manual_seed(settings.seed)
    generator = torch.Generator().manual_seed(settings.seed)
    observations = torch.as_tensor(data.observations, dtype=torch.float32)
    chunks = torch.as_tensor(data.chunks, dtype=torch.float32)
    obs_mean, obs_std = observations.mean(0), observations.std(0).clamp(min=STD_FLOOR)
    chunks = chunks - observations[:, None, PROPRIOCEPTION]  # relative to the observed pose
    flat = chunks.reshape(-1, chunks.shape[-1])
    act_mean, act_std = flat.mean(0), flat.std(0).clamp(min=STD_FLOOR)
    first = None
    yaws = None
    if settings.yaw_target and data.modes is not None:  # from the raw observations, in batches
        told = torch.as_tensor(data.modes, dtype=torch.long)
        yaws = torch.cat(
            [
                yaw_feature(observations[k : k + 8192], told[k : k + 8192])
                for k in range(0, len(observations), 8192)
            ]
        )
    if settings.target_first and data.modes is not None:  # the told rows' inputs
        slots = torch.as_tensor(data.modes[:, 0], dtype=torch.long)
        first = (target_first(observations, slots) - obs_mean) / obs_std
    observations = (observations - obs_mean) / obs_std
    chunks = (chunks - act_mean) / act_std
    mode_inputs = None
    mode_size = 0
    if settings.modes:
        if data.modes is None:
            raise ValueError(
                "TrainSettings.modes needs data with modes (studio.policies.demos.generate)"
            )
        modes = torch.as_tensor(data.modes, dtype=torch.long)
        # the FRONT value only where the data has reaches from the front: without them the
        # network is the one made before FRONT (and a recipe's checkpoint stays reproducible)
        mode_size = MODE_SIZE if bool((modes[:, 1] == FRONT).any()) else SLOTS + FACES
        mode_inputs = one_hot(modes, mode_size)
        if yaws is not None:
            mode_inputs = torch.cat([mode_inputs, yaws], -1)
    extra = mode_size + (YAW_SIZE if settings.yaw_target else 0)
    sizes = {
        "horizon": chunks.shape[1],
        "action_dim": chunks.shape[2],
        "observation_dim": observations.shape[1] + extra,
    }
    network = build_network(settings.architecture, shape, **({} if shape is not None else sizes))
    optimiser = torch.optim.AdamW(
        network.parameters(), lr=settings.learning_rate, weight_decay=1e-4
    )
    schedule = torch.optim.lr_scheduler.LambdaLR(
        optimiser, lambda i: 0.5 * (1.0 + math.cos(math.pi * i / settings.iterations))
    )
    losses: list[float] = []
    network.train()
    running = 0.0
    for i in range(settings.iterations):
        pick = torch.randint(0, chunks.shape[0], (settings.batch,), generator=generator)
        observed = observations[pick]
        if mode_inputs is not None:  # the mode, dropped in MODE_DROPOUT of the samples
            kept = torch.rand(settings.batch, 1, generator=generator) >= MODE_DROPOUT
            if first is not None:  # a dropped mode sees the scene's own order
                observed = torch.where(kept, first[pick], observed)
            observed = torch.cat([observed, mode_inputs[pick] * kept], -1)
        loss = flow_matching_loss(network, chunks[pick], observed, generator)
        optimiser.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(network.parameters(), 1.0)
        optimiser.step()
        schedule.step()
        running += loss.detach().item()
        if (i + 1) % 100 == 0:
            losses.append(running / 100)
            running = 0.0
            if progress is not None:
                progress(i + 1, losses[-1])
    network.eval()
    policy = BasePolicy(
        network,
        obs_mean,
        obs_std,
        act_mean,
        act_std,
        modes=settings.modes,
        target_first=settings.target_first,
        yaw_target=settings.yaw_target,
    )
    return policy, losses


def summary(losses: list[float]) -> dict[str, float]:
    return {"first_loss": losses[0], "final_loss": float(np.mean(losses[-5:]))} if losses else {}
