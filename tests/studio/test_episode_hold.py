"""The hold after success: run_episode goes on for HOLD_SECONDS holding the last action, and a
cube that falls out of the hand then is no success. Scripted picks in PyBullet, not a policy."""

from __future__ import annotations

import numpy as np
import pybullet as pb
import pytest

from studio.control.rollout import HOLD_SECONDS, Plan, run_episode
from studio.policies.checkpoint import load_policy
from studio.sim.expert import InverseKinematics, joint_trajectory, pick_waypoints
from studio.sim.scene import load_named
from studio.sim.world import CONTROL_HZ, StepReport, World


class ScriptedPick:
    """A planner that returns the expert's whole pick of the target as one chunk."""

    def __init__(self, ik: InverseKinematics) -> None:
        self.ik = ik

    def plan(self, world, context, decoder, generator) -> Plan:
        target = world.scene.task.target
        return Plan(joint_trajectory(world, pick_waypoints(world, target), self.ik))

    def executed(self, world: World, actions: np.ndarray) -> None:
        pass


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def policy():
    return load_policy()


def pick(policy, slip: bool) -> tuple[object, list[StepReport]]:
    """The scripted pick of single_pick; with `slip`, the cube becomes far too heavy for the
    fingers' force (50 kg) at the first step that reports success, so it falls during the hold."""
    scene = load_named("single_pick", 0)
    reports: list[StepReport] = []
    with World(scene) as world:

        def on_action(report: StepReport) -> None:
            if slip and report.success and not any(r.success for r in reports):
                cube = world.bodies[scene.task.target]
                pb.changeDynamics(cube, -1, mass=50.0, physicsClientId=world.client)
            reports.append(report)

        planner = ScriptedPick(InverseKinematics())
        result = run_episode(
            scene, 0, policy, planner, execute=10_000, world=world, on_action=on_action
        )
    return result, reports


def test_a_held_lift_is_a_success_after_the_hold(policy) -> None:
    result, reports = pick(policy, slip=False)
    first = next(i for i, r in enumerate(reports) if r.success)
    assert len(reports) == first + 1 + round(HOLD_SECONDS * CONTROL_HZ)
    assert all(r.success for r in reports[first:])
    assert result.success and result.safe and result.achieved == "red_cube"


def test_a_cube_dropped_during_the_hold_is_no_success(policy) -> None:
    result, reports = pick(policy, slip=True)
    first = next(i for i, r in enumerate(reports) if r.success)
    assert len(reports) == first + 1 + round(HOLD_SECONDS * CONTROL_HZ)
    assert not reports[-1].success  # it fell in the simulator
    assert not result.success and result.achieved is None
