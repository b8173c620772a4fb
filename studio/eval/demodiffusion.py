"""The DemoDiffusion baseline: the human wrist path, retargeted, as the policy's starting point.

At the first re-plan the wrist path (placed with its anchor) is resampled in time onto the control
ticks, at the person's own speed, and retargeted to joint positions by inverse kinematics (the
wrist's position and orientation, each step seeded with the last). Every re-plan then takes the
next H retargeted actions, open loop along the demo, noises them to the intermediate flow time τ₀
(A^τ₀ = τ₀ A_demo + (1 − τ₀) ε) and lets the policy denoise from there to τ = 1.
"""

from __future__ import annotations

import time

import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

from studio.control.rollout import Plan, robot_base, to_numpy
from studio.policies.network import BasePolicy
from studio.sim.expert import InverseKinematics
from studio.sim.world import CONTROL_HZ, World
from studio.wrist.path import WristPath

START_TAU = 0.5  # τ₀: how much of the demo survives the noising
RETARGET_TOLERANCE = 0.005  # metres


def resample(path: WristPath, positions: np.ndarray, hz: float) -> tuple[np.ndarray, Rotation]:
    """Positions (T, 3) and orientations at `hz` along the path's timestamps."""
    times = path.timestamps
    if times is None:
        times = np.arange(len(positions)) / hz  # no clock: one sample per control tick
    ticks = np.arange(times[0], times[-1] + 1e-9, 1.0 / hz)
    points = np.stack([np.interp(ticks, times, positions[:, i]) for i in range(3)], axis=1)
    if path.orientations is None:
        raise ValueError("demodiffusion needs the wrist path's orientations to retarget it")
    turns = Rotation.from_quat(path.orientations[:, [1, 2, 3, 0]])
    return points, Slerp(times, turns)(ticks)


class DemoDiffusion:
    def __init__(
        self, policy: BasePolicy, path: WristPath, steps: int, start_tau: float = START_TAU
    ) -> None:
        self.policy, self.path, self.steps, self.start_tau = policy, path, steps, start_tau
        self.joints: np.ndarray | None = None  # (T, 7) the retargeted demo
        self.index = 0

    def _retarget(self, world: World) -> np.ndarray:
        anchor = None if self.path.anchor is None else world.object_position(self.path.anchor)
        points, turns = resample(self.path, self.path.placed(anchor), CONTROL_HZ)
        ik = InverseKinematics(robot_base(world.scene))
        q = world.joint_state()[0]
        joints = []
        for k in range(len(points)):
            q = ik.solve(points[k], turns[k], q)
            if k == 0 or not self._reached(ik, q, points[k]):
                # Step-wise IK cannot follow a large turn (the wrist's first reorientation):
                # take the solution nearest the current posture among many seeds instead. Where
                # the offset wrist pose is out of the arm's reach, keep the closest local one.
                try:
                    q = ik.solve_global(points[k], turns[k], q)
                except ValueError:
                    pass
            joints.append(q)
        return np.array(joints)

    @staticmethod
    def _reached(ik: InverseKinematics, q: np.ndarray, point: np.ndarray) -> bool:
        state = ik.robot.forward(torch.as_tensor(q, dtype=torch.float64)[None])
        return float(np.linalg.norm(state.ee_pos[0].numpy() - point)) < RETARGET_TOLERANCE

    def plan(self, world, context, decoder, generator) -> Plan:
        start = time.perf_counter()
        if self.joints is None:
            self.joints = self._retarget(world)
        retarget_ms = (time.perf_counter() - start) * 1e3
        start = time.perf_counter()
        horizon = self.policy.spec.horizon
        rows = np.minimum(np.arange(self.index, self.index + horizon), len(self.joints) - 1)
        finger = world.joint_state()[1]
        demo = np.concatenate([self.joints[rows], np.full((horizon, 1), finger)], axis=1)
        proprio = self.policy.proprioception(context)
        device = context.device  # the policy's (run_episode's device)
        robot = torch.as_tensor(demo, dtype=torch.float32, device=device)
        normalised = (robot - self.policy.action_mean - proprio) / self.policy.action_std
        # drawn on the generator's device (the CPU), then moved: the same noise on any device
        noise = torch.randn(normalised.shape, generator=generator).to(device)
        actions = (self.start_tau * normalised + (1.0 - self.start_tau) * noise)[None]
        first = round(self.start_tau * self.steps)
        with torch.no_grad():
            for k in range(first, self.steps):
                tau = torch.full((1,), k / self.steps, device=device)
                actions = actions + self.policy.velocity(actions, tau, context) / self.steps
        chunk = to_numpy(self.policy.to_robot(actions[0], context))
        timings = {"retarget": retarget_ms, "policy": (time.perf_counter() - start) * 1e3}
        return Plan(chunk, timings)

    def executed(self, world: World, actions: np.ndarray) -> None:
        self.index += len(actions)
