"""Decoders: from a policy's action chunk (B, H, D) to the RobotTrajectory the energies read.

All are differentiable torch functions of the actions. An optional un-normalisation runs first,
mapping the model's normalised actions back to physical units.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, Protocol

import torch
from torch import Tensor

from energies.robot import Panda
from energies.so3 import exp_map
from energies.trajectory import RobotTrajectory

GR00T_POSITION_GAIN = (0.011, 0.011, 0.02)
GR00T_ROTATION_GAIN = (0.15, 0.15, 0.15)


class Decoder(Protocol):
    action_dim: int

    def __call__(self, actions: Tensor) -> RobotTrajectory: ...


@dataclass(frozen=True)
class Unnormalizer:
    """mean_std: x * std + mean, with (low, high) = (mean, std).
    min_max: maps [-1, 1] onto [min, max], with (low, high) = (min, max).
    """

    mode: Literal["mean_std", "min_max"]
    low: Sequence[float]
    high: Sequence[float]

    def __post_init__(self) -> None:
        if self.mode not in ("mean_std", "min_max"):
            raise ValueError(
                f"Unnormalizer.mode must be one of {{mean_std, min_max}}, got {self.mode!r}"
            )
        if len(self.low) != len(self.high):
            raise ValueError(f"Unnormalizer: low has {len(self.low)} values, high {len(self.high)}")

    def __call__(self, actions: Tensor) -> Tensor:
        low = torch.as_tensor(self.low, dtype=actions.dtype, device=actions.device)
        high = torch.as_tensor(self.high, dtype=actions.dtype, device=actions.device)
        if actions.shape[-1] != low.shape[0]:
            raise ValueError(
                f"Unnormalizer expects {low.shape[0]} action dims, got {actions.shape[-1]}"
            )
        if self.mode == "mean_std":
            return actions * high + low
        return (actions + 1.0) * 0.5 * (high - low) + low


def joint_trajectory(robot: Panda, q: Tensor, finger: Tensor, gripper: Tensor) -> RobotTrajectory:
    """The Cartesian trajectory of joint chunks q (B, H, 7) with finger openings (B, H) in
    metres; `gripper` (B, H) is kept in the policy's own units."""
    state = robot.forward(q, finger)
    return RobotTrajectory(
        ee_pos=state.ee_pos,
        ee_rot=state.ee_rot,
        sphere_centres=state.sphere_centres,
        sphere_radii=robot.sphere_radii.to(q.dtype),
        gripper=gripper,
    )


def _check_actions(actions: Tensor, dim: int, who: str) -> None:
    if actions.ndim != 3 or actions.shape[-1] != dim:
        raise ValueError(f"{who} expects actions (B, H, {dim}), got {tuple(actions.shape)}")


@dataclass
class JointPositionDecoder:
    """Absolute joint-position chunks: [q1..q7 (rad), finger opening per finger (m)] per step."""

    robot: Panda
    unnormalize: Unnormalizer | None = None
    action_dim: int = 8

    def __call__(self, actions: Tensor) -> RobotTrajectory:
        _check_actions(actions, self.action_dim, "JointPositionDecoder")
        if self.unnormalize is not None:
            actions = self.unnormalize(actions)
        return joint_trajectory(self.robot, actions[..., :7], actions[..., 7], actions[..., 7])


@dataclass
class RelativeEEDecoder:
    """Relative end-effector chunks (GR00T style): [Δx (3), Δr (3), gripper (1)] per step.

    x_i = x_{i-1} + γ_x ⊙ Δx_i and R_i = exp(γ_r ⊙ Δr_i) R_{i-1}, from the start pose (x_0, R_0);
    Δx and Δr are in the world frame, Δr a rotation vector. Collision spheres ride on each pose:
    `sphere_local` (S, 3) in the end-effector frame with `sphere_radii` (S,), for instance
    Panda.hand_spheres_in_grasp_frame(); by default one zero-radius sphere at the end effector.
    """

    start_pos: Tensor  # (3,) or (B, 3)
    start_rot: Tensor  # (3, 3) or (B, 3, 3)
    position_gain: Sequence[float] = GR00T_POSITION_GAIN
    rotation_gain: Sequence[float] = GR00T_ROTATION_GAIN
    unnormalize: Unnormalizer | None = None
    sphere_local: Tensor = field(default_factory=lambda: torch.zeros(1, 3))
    sphere_radii: Tensor = field(default_factory=lambda: torch.zeros(1))
    action_dim: int = 7

    def __call__(self, actions: Tensor) -> RobotTrajectory:
        _check_actions(actions, self.action_dim, "RelativeEEDecoder")
        if self.unnormalize is not None:
            actions = self.unnormalize(actions)
        like = {"dtype": actions.dtype, "device": actions.device}
        batch, horizon = actions.shape[:2]
        gain_x = torch.as_tensor(self.position_gain, **like)
        gain_r = torch.as_tensor(self.rotation_gain, **like)
        start_pos = self.start_pos.to(**like).expand(batch, 3)
        positions = start_pos[:, None] + torch.cumsum(actions[..., :3] * gain_x, dim=1)
        steps = exp_map(actions[..., 3:6] * gain_r)  # (B, H, 3, 3)
        rotation = self.start_rot.to(**like).expand(batch, 3, 3)
        rotations = []
        for i in range(horizon):
            rotation = steps[:, i] @ rotation
            rotations.append(rotation)
        ee_rot = torch.stack(rotations, 1)
        local = self.sphere_local.to(**like)
        centres = positions[:, :, None] + torch.einsum("bhij,sj->bhsi", ee_rot, local)
        return RobotTrajectory(
            ee_pos=positions,
            ee_rot=ee_rot,
            sphere_centres=centres,
            sphere_radii=self.sphere_radii.to(**like),
            gripper=actions[..., 6],
        )
