"""The base policy's networks: a flow-matching MLP or a chunk transformer over whole action chunks.

v_θ(A^τ, τ, o), two architectures selected by name (ARCHITECTURES; "mlp" is the bundled one):
- "mlp" (FlowMatchingMLP): the flattened chunk goes through residual blocks modulated (FiLM) by an
  embedding of the flow time τ and the observation o (proprioception and task-object poses).
- "transformer" (ChunkTransformer): like π0's action expert, one token per waypoint plus a few
  observation tokens, full self-attention, τ injected by adaptive layer norm; one velocity per
  action token.
Both are trained with the linear-path loss ‖v_θ(τA¹ + (1 − τ)A⁰, τ, o) − (A¹ − A⁰)‖², in
normalised action units.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, TypeAlias

import numpy as np
import torch
from torch import Tensor, nn

from energies.decoders import Unnormalizer
from energies.policy import PolicySpec
from studio.policies.modes import (
    FACES,
    MODE_SIZE,
    MODE_SIZES,
    SLOTS,
    Mode,
    mode_rows,
    mode_vector,
    one_hot,
)
from studio.policies.observation import target_first
from studio.policies.yaw_target import YAW_SIZE, yaw_feature


@dataclass(frozen=True)
class NetworkShape:
    horizon: int = 16
    action_dim: int = 8
    observation_dim: int = 65  # studio.policies.observation.OBSERVATION_DIM
    width: int = 256
    blocks: int = 4
    condition_width: int = 128


def time_embedding(tau: Tensor, size: int) -> Tensor:
    """Sinusoidal features of τ in [0, 1], (B,) -> (B, size)."""
    half = size // 2
    freqs = torch.exp(
        torch.linspace(0.0, math.log(1000.0), half, device=tau.device, dtype=tau.dtype)
    )
    angles = tau[:, None] * freqs[None] * math.pi
    return torch.cat([torch.sin(angles), torch.cos(angles)], -1)


class _Block(nn.Module):
    def __init__(self, width: int, condition_width: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.film = nn.Linear(condition_width, 2 * width)
        self.inner = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))

    def forward(self, x: Tensor, condition: Tensor) -> Tensor:
        scale, shift = self.film(condition).chunk(2, -1)
        return x + self.inner(self.norm(x) * (1.0 + scale) + shift)


class FlowMatchingMLP(nn.Module):
    def __init__(self, shape: NetworkShape = NetworkShape()) -> None:
        super().__init__()
        self.shape = shape
        flat = shape.horizon * shape.action_dim
        self.condition = nn.Sequential(
            nn.Linear(shape.condition_width + shape.observation_dim, shape.condition_width),
            nn.SiLU(),
            nn.Linear(shape.condition_width, shape.condition_width),
            nn.SiLU(),
        )
        self.inp = nn.Linear(flat, shape.width)
        self.blocks = nn.ModuleList(
            _Block(shape.width, shape.condition_width) for _ in range(shape.blocks)
        )
        self.out = nn.Sequential(nn.LayerNorm(shape.width), nn.Linear(shape.width, flat))

    def forward(self, actions: Tensor, tau: Tensor, observation: Tensor) -> Tensor:
        """actions (B, H, D), tau (B,), observation (B, O) -> velocity (B, H, D)."""
        condition = self.condition(
            torch.cat([time_embedding(tau, self.shape.condition_width), observation], -1)
        )
        x = self.inp(actions.flatten(1))
        for block in self.blocks:
            x = block(x, condition)
        return self.out(x).view_as(actions)


@dataclass(frozen=True)
class TransformerShape:
    horizon: int = 16
    action_dim: int = 8
    observation_dim: int = 65  # studio.policies.observation.OBSERVATION_DIM
    width: int = 256
    layers: int = 4
    heads: int = 4
    observation_tokens: int = 2  # the observation vector projected to this many tokens
    mlp_ratio: int = 4


def _modulate(x: Tensor, shift: Tensor, scale: Tensor) -> Tensor:
    """adaLN: a (B, T, W) normalised stream shifted and scaled per sample by (B, W)."""
    return x * (1.0 + scale[:, None]) + shift[:, None]


class _TransformerLayer(nn.Module):
    """Pre-norm self-attention and GELU MLP, each with adaLN shift, scale and gate from τ (DiT)."""

    def __init__(self, width: int, heads: int, mlp_ratio: int) -> None:
        super().__init__()
        if width % heads:
            raise ValueError(f"TransformerShape.width ({width}) must divide by heads ({heads})")
        self.heads = heads
        self.norm1 = nn.LayerNorm(width, elementwise_affine=False)
        self.qkv = nn.Linear(width, 3 * width)
        self.proj = nn.Linear(width, width)
        self.norm2 = nn.LayerNorm(width, elementwise_affine=False)
        self.mlp = nn.Sequential(
            nn.Linear(width, mlp_ratio * width), nn.GELU(), nn.Linear(mlp_ratio * width, width)
        )
        self.modulation = nn.Linear(width, 6 * width)

    def forward(self, x: Tensor, condition: Tensor) -> Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = self.modulation(condition).chunk(6, -1)
        batch, tokens, width = x.shape
        qkv = self.qkv(_modulate(self.norm1(x), shift1, scale1))
        q, k, v = qkv.view(batch, tokens, 3, self.heads, width // self.heads).unbind(2)
        attended = nn.functional.scaled_dot_product_attention(
            q.transpose(1, 2), k.transpose(1, 2), v.transpose(1, 2)
        )
        attended = attended.transpose(1, 2).reshape(batch, tokens, width)
        x = x + (1.0 + gate1[:, None]) * self.proj(attended)
        return x + (1.0 + gate2[:, None]) * self.mlp(_modulate(self.norm2(x), shift2, scale2))


class ChunkTransformer(nn.Module):
    """H action tokens (one per waypoint, linear embedding plus a learned position) and
    `observation_tokens` tokens projected from the observation vector attend to each other in
    `layers` pre-norm layers; a sinusoidal embedding of τ through an MLP conditions every layer and
    the output norm by adaLN. The action tokens' outputs are the velocity, (B, H, D)."""

    def __init__(self, shape: TransformerShape = TransformerShape()) -> None:
        super().__init__()
        self.shape = shape
        width = shape.width
        self.action_in = nn.Linear(shape.action_dim, width)
        self.position = nn.Parameter(0.02 * torch.randn(shape.horizon, width))
        self.observation_in = nn.Linear(shape.observation_dim, shape.observation_tokens * width)
        self.observation_position = nn.Parameter(
            0.02 * torch.randn(shape.observation_tokens, width)
        )
        self.time = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.layers = nn.ModuleList(
            _TransformerLayer(width, shape.heads, shape.mlp_ratio) for _ in range(shape.layers)
        )
        self.out_norm = nn.LayerNorm(width, elementwise_affine=False)
        self.out_modulation = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, shape.action_dim)

    def forward(self, actions: Tensor, tau: Tensor, observation: Tensor) -> Tensor:
        """actions (B, H, D), tau (B,), observation (B, O) -> velocity (B, H, D)."""
        shape = self.shape
        condition = nn.functional.silu(self.time(time_embedding(tau, shape.width)))
        action_tokens = self.action_in(actions) + self.position
        observation_tokens = self.observation_in(observation).view(
            -1, shape.observation_tokens, shape.width
        )
        x = torch.cat([action_tokens, observation_tokens + self.observation_position], 1)
        for layer in self.layers:
            x = layer(x, condition)
        shift, scale = self.out_modulation(condition).chunk(2, -1)
        x = _modulate(self.out_norm(x[:, : shape.horizon]), shift, scale)
        return self.out(x)


Architecture: TypeAlias = Literal["mlp", "transformer"]
ChunkNetwork: TypeAlias = FlowMatchingMLP | ChunkTransformer
ShapeOf: TypeAlias = NetworkShape | TransformerShape
ARCHITECTURES: tuple[Architecture, ...] = ("mlp", "transformer")


def architecture_of(network: ChunkNetwork) -> Architecture:
    return "transformer" if isinstance(network, ChunkTransformer) else "mlp"


def build_network(architecture: str, shape: ShapeOf | None = None, **fields: int) -> ChunkNetwork:
    """The named architecture with `shape` (or its default shape with `fields` replaced)."""
    if architecture not in ARCHITECTURES:
        raise ValueError(
            f"architecture must be one of {{{', '.join(ARCHITECTURES)}}}, got {architecture!r}"
        )
    if architecture == "transformer":
        if shape is None:
            shape = TransformerShape(**fields)
        if not isinstance(shape, TransformerShape):
            raise ValueError(f"architecture 'transformer' needs a TransformerShape, got {shape}")
        return ChunkTransformer(shape)
    if shape is None:
        shape = NetworkShape(**fields)
    if not isinstance(shape, NetworkShape):
        raise ValueError(f"architecture 'mlp' needs a NetworkShape, got {shape}")
    return FlowMatchingMLP(shape)


PROPRIOCEPTION = slice(0, 8)  # (q1..q7, finger) at the front of every observation


class BasePolicy:
    """FlowPolicy over normalised absolute joint-position chunks (H = 16, 7 joints + gripper),
    with either network (FlowMatchingMLP or ChunkTransformer).

    prepare(observation (O,)) returns the normalised observation; velocity broadcasts it over any
    number of chunks. A chunk is normalised relative to where the robot is: a = (A − p) / std − m,
    with p the observed (q, finger); so the sampled values are absolute targets once mapped back,
    and the network spends its precision on the motion, not on copying the current pose.
    `unnormalizer(context)` gives the decoder's map to radians and metres, `to_robot` applies it.

    With `modes` the network is mode-conditioned (studio.policies.modes): its input is the
    normalised observation followed by a mode one-hot; prepare(observation, mode) appends it (no
    mode: zeros, the unconditioned mixture). With `target_first` as well, the mode's object is
    also moved into the observation's first place (studio.policies.observation.target_first).
    With `yaw_target` the mode's input also carries the hand's remaining turn to the mode's grasp
    yaw (studio.policies.yaw_target), after the one-hot. `keeps_first_mode`: the look-ahead keeps
    the mode it first chose for the whole episode (studio.control.mode_choice.committed), the
    setting calibrated for such a checkpoint.
    """

    def __init__(
        self,
        network: ChunkNetwork,
        observation_mean: Tensor | None = None,
        observation_std: Tensor | None = None,
        action_mean: Tensor | None = None,
        action_std: Tensor | None = None,
        steps: int = 10,
        modes: bool = False,
        target_first: bool = False,
        yaw_target: bool = False,
        keeps_first_mode: bool = False,
    ) -> None:
        if target_first and not modes:
            raise ValueError("target_first needs a mode-conditioned network (modes=True)")
        if yaw_target and not modes:
            raise ValueError("yaw_target needs a mode-conditioned network (modes=True)")
        if keeps_first_mode and not modes:
            raise ValueError("keeps_first_mode needs a mode-conditioned network (modes=True)")
        shape = network.shape
        self.network = network.eval()
        self.spec = PolicySpec(shape.horizon, shape.action_dim, "joint_position", steps)
        self.conditioned = modes  # whether the network takes a mode (studio.policies.modes)
        self.target_first = target_first
        self.yaw_target = yaw_target
        self.keeps_first_mode = keeps_first_mode
        extra = YAW_SIZE if yaw_target else 0
        # a mode one-hot of MODE_SIZE values, or one fewer in checkpoints made before FRONT
        raw_dim = observation_mean.shape[0] if observation_mean is not None else None
        if raw_dim is None:
            raw_dim = shape.observation_dim - (MODE_SIZE + extra if modes else 0)
        self.mode_size = shape.observation_dim - raw_dim - extra if modes else 0
        if modes and self.mode_size not in MODE_SIZES:
            raise ValueError(
                f"a mode-conditioned network's input is the observation plus {SLOTS + FACES} or "
                f"{MODE_SIZE} mode values; got {shape.observation_dim} for {raw_dim}"
            )
        self.knows_front = self.mode_size == MODE_SIZE  # can be told a reach from the front

        def given(value: Tensor | None, fill: float, size: int) -> Tensor:
            return torch.full((size,), fill) if value is None else value.float()

        self.observation_mean = given(observation_mean, 0.0, raw_dim)
        self.observation_std = given(observation_std, 1.0, raw_dim)
        self.action_mean = given(action_mean, 0.0, shape.action_dim)  # of A − p
        self.action_std = given(action_std, 1.0, shape.action_dim)

    def proprioception(self, context: Tensor) -> Tensor:
        """The observed (q, finger) (8,) behind a context from prepare."""
        return self.raw_observation(context)[0, PROPRIOCEPTION]

    def raw_observation(self, context: Tensor) -> Tensor:
        """The raw observations (N, O) behind contexts (N, ·) from prepare (any mode dropped)."""
        size = self.observation_mean.shape[0]
        raw = context[:, :size] * self.observation_std + self.observation_mean
        if not self.target_first:
            return raw
        hot = context[:, size : size + SLOTS]
        slots = torch.where(hot.sum(1) > 0, hot.argmax(1), -1)
        return target_first(raw, slots)  # the swap is its own inverse

    def condition(self, raw: Tensor, modes: Tensor) -> Tensor:
        """The network inputs (N, ·) of raw observations (N, O) told modes (N, 2) (a negative
        slot: no mode) for a mode-conditioned policy."""
        parts = [one_hot(modes.cpu(), self.mode_size).to(raw.device)]
        if self.yaw_target:  # read in the scene's order, where the slot indices point
            parts.append(yaw_feature(raw, modes))
        if self.target_first:
            raw = target_first(raw, modes[:, 0])
        normalised = (raw - self.observation_mean) / self.observation_std
        return torch.cat([normalised, *parts], -1)

    def unnormalizer(self, context: Tensor) -> Unnormalizer:
        offset = self.proprioception(context) + self.action_mean
        return Unnormalizer("mean_std", offset.tolist(), self.action_std.tolist())

    def to_robot(self, actions: Tensor, context: Tensor) -> Tensor:
        """Normalised chunks (..., H, D) -> joint targets in radians and finger openings in m."""
        return actions * self.action_std + self.action_mean + self.proprioception(context)

    def to(self, device: torch.device | str) -> BasePolicy:
        """Moves the network and the normalisation to `device`, in place; returns the policy."""
        self.network.to(device)
        self.observation_mean = self.observation_mean.to(device)
        self.observation_std = self.observation_std.to(device)
        self.action_mean = self.action_mean.to(device)
        self.action_std = self.action_std.to(device)
        return self

    def prepare(self, observation: Tensor | np.ndarray, mode: Mode | None = None) -> Tensor:
        """The context (1, O) of one raw observation, with `mode`'s one-hot appended for a
        mode-conditioned policy (None: the unconditioned zeros)."""
        device = self.observation_mean.device
        observation = torch.as_tensor(observation, dtype=torch.float32, device=device).reshape(
            1, -1
        )
        expected = self.observation_mean.shape[0]
        if observation.shape[1] != expected:
            raise ValueError(f"observation must have {expected} values, got {observation.shape[1]}")
        if self.conditioned:
            return self.condition(observation, mode_rows(mode, 1))
        if mode is not None:
            raise ValueError("this policy takes no mode (it was trained without modes)")
        return self.observed(observation)

    def observed(self, raw: Tensor) -> Tensor:
        """The network inputs (N, O) of raw observations (N, O) for an unconditioned policy."""
        return (raw - self.observation_mean) / self.observation_std

    def with_mode(self, context: Tensor, mode: Mode | None) -> Tensor:
        """`context` (from prepare) conditioned on `mode` instead of the one it has."""
        if not self.conditioned:
            raise ValueError("this policy takes no mode (it was trained without modes)")
        if self.target_first or self.yaw_target:  # the inputs depend on the mode and the scene
            return self.condition(self.raw_observation(context), mode_rows(mode, len(context)))
        raw = context[:, : self.observation_mean.shape[0]]
        told = mode_vector(mode, context.device, self.mode_size).expand(len(raw), -1)
        return torch.cat([raw, told], -1)

    def velocity(self, actions: Tensor, tau: Tensor, context: Tensor) -> Tensor:
        """One context (1, ·) for every chunk, or one per chunk (B, ·)."""
        if context.shape[0] != actions.shape[0]:
            context = context.expand(actions.shape[0], -1)
        return self.network(actions, tau, context)
