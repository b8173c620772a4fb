"""Rotation helpers that stay smooth (and gradcheck-clean) at zero angle.

Ours rather than a library's, because the gradient must be exact at zero angle:
pytorch_kinematics.transforms.axis_angle_to_matrix has a NaN derivative there (its masked
sin(θ/2)/θ branch is 0/0), so3_exp_map clamps θ² and so is slightly off near zero, and roma is
not a dependency. None of them is faster (`python -m studio.bench.rotations`; docs/calibration.md).
"""

from __future__ import annotations

import torch
from torch import Tensor


def skew(v: Tensor) -> Tensor:
    """(..., 3) -> (..., 3, 3) with skew(a) @ b == a x b."""
    x, y, z = v.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], -1).reshape(*v.shape[:-1], 3, 3)


def exp_map(rotvec: Tensor) -> Tensor:
    """Rotation vectors (..., 3) (axis times angle, radians) -> rotation matrices (..., 3, 3).

    Rodrigues' formula with Taylor series for sin(θ)/θ and (1 − cos θ)/θ² below 1e-4 rad, so the
    value and its gradient are finite and exact at θ = 0.
    """
    theta_sq = (rotvec * rotvec).sum(-1, keepdim=True)[..., None]  # (..., 1, 1)
    small = theta_sq < 1e-8
    safe_sq = torch.where(small, torch.ones_like(theta_sq), theta_sq)
    theta = safe_sq.sqrt()
    a = torch.where(small, 1.0 - theta_sq / 6.0, torch.sin(theta) / theta)
    b = torch.where(small, 0.5 - theta_sq / 24.0, (1.0 - torch.cos(theta)) / safe_sq)
    k = skew(rotvec)
    eye = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return eye + a * k + b * (k @ k)
