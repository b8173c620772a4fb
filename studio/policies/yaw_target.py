"""The grasp yaw a mode asks for, as the network's input: how far the hand still has to turn.

A mode's face (studio.policies.modes) is a multiple of 90° from the target cube's face-aligned
yaw nearest the hand's start (studio.sim.expert.grasp_yaw). To turn the wrist there, a network told
only the face has to work out that yaw from the cube's (cos 4ψ, sin 4ψ) and the hand's yaw from
its seven joints; an MLP does so only roughly, and a hand far off the cube's faces lands a finger
on the cube and jams it (the trace is in docs/calibration.md). With
`yaw_target`, the mode's input carries (sin r, cos r) of the remaining turn r = θ* − φ, computed
exactly from the observation:
  θ* = ψ₀ + YAW_FACES[face] · 90°, ψ₀ the cube's face-aligned yaw nearest start_hand_yaw()
  φ  = the grasp frame's yaw, forward kinematics of the observed joints (robot base at the origin,
       as in every shipped scene)
For a drawer, a reach from the front, or no mode, both values are 0.

ψ₀ is taken nearest the scene's start hand yaw instead of each episode's own (jittered) start:
the two agree unless the cube's faces are near 45° from the hand, which no shipped scene draws.
"""

from __future__ import annotations

import math
from functools import cache

import torch
from torch import Tensor

from energies.robot import Panda
from studio.policies.modes import FACES, SLOTS
from studio.policies.observation import DRAWER_KIND, SLOT_SIZE, SLOTS_AT
from studio.sim.expert import YAW_FACES

YAW_SIZE = 2  # (sin r, cos r)
START_Q = (0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785)  # every shipped scene's start pose


@cache
def _robot(device: str) -> Panda:
    """One robot model per device, built when first needed."""
    return Panda(device=device)


def hand_yaw(rotation: Tensor) -> Tensor:
    """(N, 3, 3) grasp-frame rotations -> (N,) yaw: the direction of the frame's x axis (the
    fingers' closing line) in the world x–y plane, as studio.sim.expert.top_down(yaw) has it."""
    return torch.atan2(rotation[:, 1, 0], rotation[:, 0, 0])


@cache
def start_hand_yaw() -> float:
    """The hand's yaw at START_Q (computed once, when first needed: not at import)."""
    state = _robot("cpu").forward(torch.tensor([START_Q], dtype=torch.float64))
    return float(hand_yaw(state.ee_rot)[0])


def target_yaw(cos4: Tensor, sin4: Tensor, faces: Tensor) -> Tensor:
    """θ* (N,) of a cube seen as (cos 4ψ, sin 4ψ) (N,) grasped on face indices `faces` (N,)."""
    psi = torch.atan2(sin4, cos4) / 4  # one of the four equivalent yaws
    quarter = math.pi / 2
    start = start_hand_yaw()
    fold = torch.remainder(psi - start + quarter / 2, quarter) - quarter / 2
    nearest = start + fold
    offsets = torch.tensor(YAW_FACES, dtype=cos4.dtype, device=cos4.device)
    return nearest + offsets[faces.clamp(0, FACES - 1)] * quarter


def yaw_feature(raw: Tensor, modes: Tensor) -> Tensor:
    """(N, YAW_SIZE) of raw observations (N, 65) in the scene's order, told modes (N, 2)."""
    device = raw.device
    modes = modes.to(device)
    slot, face = modes[:, 0], modes[:, 1]
    given = (slot >= 0) & (slot < SLOTS) & (face < FACES) & (raw[:, DRAWER_KIND] < 0.5)
    out = torch.zeros(raw.shape[0], YAW_SIZE, dtype=raw.dtype, device=device)
    rows = torch.nonzero(given).flatten()
    if len(rows) == 0:
        return out
    base = SLOTS_AT + SLOT_SIZE * slot[rows]
    cos4 = raw[rows, base + 6].double()
    sin4 = raw[rows, base + 7].double()
    theta = target_yaw(cos4, sin4, face[rows])
    robot = _robot(str(device))
    with torch.no_grad():
        phi = hand_yaw(robot.forward(raw[rows, :7].to(robot.dtype)).ee_rot)
    remaining = theta - phi.to(theta.dtype)
    out[rows] = torch.stack([torch.sin(remaining), torch.cos(remaining)], -1).to(raw.dtype)
    return out
