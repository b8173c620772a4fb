"""Adapters for the flow policies people use: LeRobot's π0 / π0.5 / SmolVLA and openpi's pi0.

Their conventions (read from their sources; the libraries are not imported here, nor needed):
t = 1 is noise and t = 0 the action, v_lib = noise − action, x ← x + dt·v_lib with dt = −1/N,
so the clean estimate is x_t − t·v_lib; chunks are padded to 32 action dims; `sample_actions` is
decorated no_grad, so a guided sampler calls the model's `denoise_step` itself, under
enable_grad (never inference_mode), after the observation's prefix (the image and language KV
cache) has been computed once and detached. Ours: τ = 1 − t, v = −v_lib (energies.policy).

What the model's actions mean is the decoder's business, not the policy's:
- normalised outputs: `energies.Unnormalizer` (π0 and SmolVLA mean/std: "mean_std" with the
  processor's mean and std; π0.5 quantiles: "min_max" with its q01 and q99);
- π0-family actions relative to the state: `StateOffsetDecoder`;
- pi05_droid's 15 × 8 joint-velocity chunks, integrated as q0 + 0.05·cumsum(clamp(a, −1, 1)):
  `JointVelocityDecoder`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from energies.decoders import Decoder, joint_trajectory
from energies.policy import ActionSpace, PolicySpec
from energies.robot import Panda
from energies.trajectory import RobotTrajectory

MODEL_ACTION_DIM = 32  # LeRobot's and openpi's padded action width


class DenoiseStepPolicy:
    """A FlowPolicy over a model's `denoise_step(**prefix, x_t=..., timestep=...)`.

    `prefix(observation)` returns the keyword arguments denoise_step needs besides x_t and
    timestep (LeRobot/openpi: state, prefix_pad_masks, past_key_values); it runs once per chunk,
    without gradient. Our chunks hold the first `action_dim` of the model's `model_dim` dims; the
    rest are zero padding in, and dropped out.
    """

    def __init__(
        self,
        denoise_step: Callable[..., Tensor],
        prefix: Callable[[Any], Mapping[str, Any]],
        horizon: int,
        action_dim: int,
        model_dim: int = MODEL_ACTION_DIM,
        steps: int = 10,
        action_space: ActionSpace = "joint_position",
    ) -> None:
        if not 1 <= action_dim <= model_dim:
            raise ValueError(f"action_dim must be in [1, {model_dim}], got {action_dim}")
        self.spec = PolicySpec(horizon, action_dim, action_space, steps)
        self.model_dim = model_dim
        self._denoise_step = denoise_step
        self._prefix = prefix

    def prepare(self, observation: Any) -> dict[str, Any]:
        with torch.no_grad():
            return dict(self._prefix(observation))

    def velocity(self, actions: Tensor, tau: Tensor, context: Mapping[str, Any]) -> Tensor:
        # Under enable_grad when the sampler wants the policy's Jacobian, even inside no_grad.
        with torch.enable_grad() if actions.requires_grad else torch.no_grad():
            pad = actions.new_zeros(*actions.shape[:-1], self.model_dim - actions.shape[-1])
            x_t = torch.cat([actions, pad], dim=-1)
            v_lib = self._denoise_step(**context, x_t=x_t, timestep=1.0 - tau)
            return -v_lib[..., : actions.shape[-1]]


def lerobot_pi0(
    policy: Any, prefix: Callable[[Any], Mapping[str, Any]], action_dim: int, horizon: int = 50
) -> DenoiseStepPolicy:
    """LeRobot's PI0Policy / PI05Policy / SmolVLAPolicy: their flow model is `policy.model` with
    denoise_step(state, prefix_pad_masks, past_key_values, x_t, timestep); `prefix` computes the
    first three from a batch as the model's sample_actions does (embed_prefix and one forward of
    the VLM with use_cache)."""
    return DenoiseStepPolicy(policy.model.denoise_step, prefix, horizon, action_dim)


def openpi_pi0(
    model: Any, prefix: Callable[[Any], Mapping[str, Any]], action_dim: int = 8, horizon: int = 15
) -> DenoiseStepPolicy:
    """openpi's PyTorch PI0Pytorch (pi0, pi05_droid: 15 × 8 joint velocities and gripper)."""
    return DenoiseStepPolicy(model.denoise_step, prefix, horizon, action_dim)


@dataclass
class StateOffsetDecoder:
    """Actions relative to the state (the π0 family): a + state on the dims in `mask`, then the
    inner decoder. offset (D,), mask (D,) of 0/1."""

    inner: Decoder
    offset: Tensor
    mask: Tensor

    def __call__(self, actions: Tensor) -> RobotTrajectory:
        shift = (self.offset * self.mask).to(actions)
        return self.inner(actions + shift)


@dataclass
class JointVelocityDecoder:
    """DROID joint velocities: q_i = q0 + dt·Σ_{j≤i} clamp(a_j, −1, 1) for the 7 joints; the 8th
    dim is the gripper in [0, 1] (1 closed), as finger opening 0.04·(1 − g) metres."""

    robot: Panda
    q0: Tensor  # (7,) the joints when the chunk starts
    dt: float = 0.05
    action_dim: int = 8

    def __call__(self, actions: Tensor) -> RobotTrajectory:
        if actions.ndim != 3 or actions.shape[-1] != self.action_dim:
            shape = tuple(actions.shape)
            raise ValueError(f"JointVelocityDecoder expects (B, H, {self.action_dim}), got {shape}")
        steps = actions[..., :7].clamp(-1.0, 1.0)
        q = self.q0.to(actions) + self.dt * torch.cumsum(steps, dim=1)
        finger = 0.04 * (1.0 - actions[..., 7].clamp(0.0, 1.0))
        return joint_trajectory(self.robot, q, finger, actions[..., 7])
