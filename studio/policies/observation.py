"""What the base policy sees: proprioception and the poses of the scene's task objects.

Not the instruction, not the obstacles (as a VLA that cannot ground them). Layout, 65 values:
  [0:7]   arm joint positions (rad)       [7]      finger opening (m)
  [8:11]  grasp-frame position (forward kinematics of the joints, world frame)
  [11:14] grasp-frame linear velocity (m/s): where the arm is heading, so that a re-plan keeps
          to the candidate the last chunk was going for
  [14:50] 4 candidate slots in the scene's order, each (x, y, z, x − ee, y − ee, z − ee,
          cos 4ψ, sin 4ψ, present); 4ψ because a cube looks the same every quarter turn
  [50:63] top handle (x, y, z, offset from ee), bottom handle (same), 1 if there is a cabinet
  [63:65] task kind one-hot: (pick or reach, drawer)
The offsets from the end effector are redundant but spare the network learning the kinematics.
"""

from __future__ import annotations

import math

import numpy as np
import pybullet as pb
from torch import Tensor

from studio.sim.world import World

CANDIDATE_SLOTS = 4
OBSERVATION_DIM = 65


def observe(world: World) -> np.ndarray:
    q, finger = world.joint_state()
    ee, _ = world.ee_pose()
    velocity = world.ee_velocity()
    slots = np.zeros((CANDIDATE_SLOTS, 9))
    for i, obj in enumerate(world.scene.candidates()[:CANDIDATE_SLOTS]):
        pos, quat = pb.getBasePositionAndOrientation(
            world.bodies[obj.name], physicsClientId=world.client
        )
        yaw = pb.getEulerFromQuaternion(quat)[2]
        slots[i] = (*pos, *(np.asarray(pos) - ee), math.cos(4 * yaw), math.sin(4 * yaw), 1.0)
    drawers = np.zeros(13)
    # a world rebuilt from an uploaded cloud has no cabinet: its slots stay 0, as a missing
    # candidate's do
    if world.scene.task.kind == "drawer" and world.scene.task.target in world.bodies:
        top, bottom = world.handle_position("top"), world.handle_position("bottom")
        drawers[:12] = np.concatenate([top, top - ee, bottom, bottom - ee])
        drawers[12] = 1.0
    kind = np.array([0.0, 1.0]) if world.scene.task.kind == "drawer" else np.array([1.0, 0.0])
    parts = [q, [finger], ee, velocity, slots.ravel(), drawers, kind]
    return np.concatenate(parts).astype(np.float32)


def imagined(
    observation: Tensor, q: Tensor, finger: Tensor, ee: Tensor, velocity: Tensor
) -> Tensor:
    """Observations (N, 65) as they would read with the arm moved to joints q (N, 7), finger
    opening (N,), grasp frame at ee (N, 3) heading at velocity (N, 3); the objects where they
    are (a look-ahead before anything is grasped). Offsets from the end effector follow ee."""
    out = observation.clone()
    out[:, 0:7], out[:, 7], out[:, 8:11], out[:, 11:14] = q, finger, ee, velocity
    for i in range(CANDIDATE_SLOTS):
        base = SLOTS_AT + SLOT_SIZE * i
        present = out[:, base + 8 : base + 9]
        out[:, base + 3 : base + 6] = (out[:, base : base + 3] - ee) * present
    cabinet = out[:, 62:63]
    for base in (50, 56):  # the top and the bottom handle
        out[:, base + 3 : base + 6] = (out[:, base : base + 3] - ee) * cabinet
    return out


SLOT_SIZE = 9
SLOTS_AT = 14  # where the candidate slots begin
HANDLE_SIZE = 6  # a handle's (x, y, z, offset from ee)
DRAWER_KIND = 64  # the task kind one-hot's drawer entry


def target_first(observation: Tensor, slots: Tensor) -> Tensor:
    """Observations (N, 65) with each row's mode object moved into the first place: candidate
    slot k swapped with slot 0 (pick, reach), or the bottom handle with the top one (drawer,
    slot 1). A row whose slot is 0 or negative (no mode) is unchanged. Its own inverse.

    A network told its target this way reads "the target is the first object" in every task, so
    what it learnt picking the only cube of single_pick applies to any cube of multi_choice; a
    slot one-hot instead asks an MLP to learn a gate per slot."""
    out = observation.clone()
    slots = slots.to(observation.device)
    drawer = observation[:, DRAWER_KIND] > 0.5
    first = slice(SLOTS_AT, SLOTS_AT + SLOT_SIZE)
    for k in range(1, CANDIDATE_SLOTS):
        rows = (slots == k) & ~drawer
        other = slice(SLOTS_AT + SLOT_SIZE * k, SLOTS_AT + SLOT_SIZE * (k + 1))
        out[rows, first], out[rows, other] = observation[rows, other], observation[rows, first]
    rows = (slots == 1) & drawer
    top, bottom = slice(50, 50 + HANDLE_SIZE), slice(56, 56 + HANDLE_SIZE)
    out[rows, top], out[rows, bottom] = observation[rows, bottom], observation[rows, top]
    return out
