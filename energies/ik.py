"""Batched damped-least-squares inverse kinematics for the Panda's grasp frame.

Each iteration takes the geometric Jacobian from the forward kinematics (joint j's world axis a_j
and origin o_j: ∂p/∂q_j = a_j × (p − o_j), ∂ω/∂q_j = a_j) and solves
dq = Jᵀ (J Jᵀ + λ² I)⁻¹ e for the stacked position and (weighted) orientation error, then clamps
to the datasheet limits. Used to retarget paths to joints and by the scripted demonstrator.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from energies.robot import ARM_JOINTS, Panda

JOINT_FRAMES = tuple(name.replace("joint", "link") for name in ARM_JOINTS)


@dataclass(frozen=True)
class IKResult:
    q: Tensor  # (N, 7)
    position_error: Tensor  # (N,) metres
    rotation_error: Tensor  # (N,) radians


def rotation_error(current: Tensor, target: Tensor) -> Tensor:
    """(N, 3, 3) pair -> rotation vector (N, 3) of target · currentᵀ (exact angle, axis).

    Near π the skew part vanishes; there the axis comes from the symmetric part (its largest
    column, the sign fixed by the skew part where it still has one).

    Ours rather than pytorch_kinematics.transforms' matrix_to_quaternion -> standardize ->
    quaternion_to_axis_angle (equal to rounding) or roma's rotmat_to_rotvec: both are slower at
    the IK's small batches (`python -m studio.bench.rotations`; docs/calibration.md)."""
    relative = target @ current.transpose(-1, -2)
    cos = ((relative.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0).clamp(-1.0, 1.0)
    angle = torch.acos(cos)
    skew = torch.stack(
        [
            relative[:, 2, 1] - relative[:, 1, 2],
            relative[:, 0, 2] - relative[:, 2, 0],
            relative[:, 1, 0] - relative[:, 0, 1],
        ],
        -1,
    )
    sin = torch.sin(angle)
    scale = torch.where(
        sin.abs() > 1e-6, angle / (2.0 * sin.clamp(min=1e-12)), torch.full_like(sin, 0.5)
    )
    small_angle = skew * scale[:, None]
    # Near a half turn: (R + Rᵀ)/2 = cos θ I + (1 − cos θ) a aᵀ gives a aᵀ exactly.
    eye = torch.eye(3, dtype=relative.dtype, device=relative.device)
    symmetric = (relative + relative.transpose(-1, -2)) / 2.0
    outer = (symmetric - cos[:, None, None] * eye) / (1.0 - cos[:, None, None]).clamp(min=1e-12)
    column = outer.diagonal(dim1=-2, dim2=-1).argmax(-1)
    picked = outer[torch.arange(outer.shape[0]), :, column]  # (N, 3) = a * a_c
    axis = picked / picked.norm(dim=-1, keepdim=True).clamp(min=1e-12)
    sign = torch.where((axis * skew).sum(-1) < 0, -1.0, 1.0).to(axis)
    half_turn = axis * sign[:, None] * angle[:, None]
    near_pi = cos < -0.99
    return torch.where(near_pi[:, None], half_turn, small_angle)


def inverse_kinematics(
    robot: Panda,
    position: Tensor,
    rotation: Tensor | None,
    seed: Tensor,
    iterations: int = 100,
    damping: float = 0.05,
    rotation_weight: float = 0.3,
    tolerance: float = 1e-5,
    rest: Tensor | None = None,
    rest_gain: float = 0.1,
) -> IKResult:
    """Joint positions reaching grasp-frame poses: position (N, 3), rotation (N, 3, 3) or None
    (position only), from seed (N, 7). Errors are those left after the last iteration.

    With `rest` (7,) the redundant (null-space) motion pulls towards that posture by `rest_gain`
    per iteration, so the arm's posture is a smooth function of the target."""
    frames = [robot.frame_names.index(name) for name in JOINT_FRAMES]
    q = seed.to(robot.dtype).clone()
    position = position.to(q)
    target_rot = None if rotation is None else rotation.to(q)
    lower, upper = robot.lower, robot.upper
    eye = torch.eye(6 if target_rot is not None else 3, dtype=q.dtype, device=q.device)
    for _ in range(iterations):
        state = robot.forward(q)
        axes = state.frame_rot[:, frames, :, 2]  # (N, 7, 3): revolute axes are z in the URDF
        origins = state.frame_pos[:, frames]
        linear = torch.linalg.cross(axes, state.ee_pos[:, None] - origins).transpose(1, 2)
        error_p = position - state.ee_pos
        if target_rot is not None:
            error_r = rotation_error(state.ee_rot, target_rot)
            jac = torch.cat([linear, rotation_weight * axes.transpose(1, 2)], 1)
            error = torch.cat([error_p, rotation_weight * error_r], -1)
        else:
            jac, error = linear, error_p
        if rest is None and float(error.norm(dim=-1).max()) < tolerance:
            break
        pseudo = jac.transpose(1, 2) @ torch.linalg.inv(
            jac @ jac.transpose(1, 2) + damping**2 * eye
        )
        step = (pseudo @ error[..., None])[..., 0]
        if rest is not None:
            null = torch.eye(7, dtype=q.dtype, device=q.device) - pseudo @ jac
            step = step + (null @ (rest_gain * (rest.to(q) - q))[..., None])[..., 0]
        q = torch.minimum(torch.maximum(q + step, lower), upper)
    state = robot.forward(q)
    rot_err = (
        torch.zeros(q.shape[0], dtype=q.dtype)
        if target_rot is None
        else rotation_error(state.ee_rot, target_rot).norm(dim=-1)
    )
    return IKResult(q, (position - state.ee_pos).norm(dim=-1), rot_err)
