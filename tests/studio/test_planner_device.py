"""The guided planning step on device "cpu" plans what it planned before `--device` existed.

The reference numbers are the first chunk of single_pick seed 0 under `full` (default config,
noise seed 0), computed at the commit before the device was threaded through (ff21c7f)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder
from studio.eval.conditions import make_planner
from studio.eval.experiments import default_config
from studio.policies.checkpoint import load_policy
from studio.policies.observation import observe
from studio.rollout import EXECUTE, Plan, robot_model
from studio.scene import load_named
from studio.world import World

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# actions[[0, 7, 15]] of that chunk, robot units (7 joints in rad, the finger opening in m)
BEFORE = [
    [0.100449, -0.247906, -0.002527, -2.422662, 0.028302, 1.720398, 0.752847, 0.039836],
    [0.07537, 0.105715, 0.087619, -2.353046, 0.027388, 2.183181, 0.893348, 0.039792],
    [0.146243, 0.503856, 0.04499, -2.040129, -0.056458, 2.374937, 1.06563, 0.039713],
]


@pytest.fixture(scope="module")
def policy():
    return load_policy()


def first_plan(policy, device: str | None) -> Plan:
    """The guided planner's first chunk, its decoder's robot on `device` (None: as before)."""
    scene = load_named("single_pick", 0)
    planner = make_planner("full", policy, default_config("single_pick"), None, EXECUTE)
    robot = robot_model(scene) if device is None else robot_model(scene, device)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
        return planner.plan(world, context, decoder, torch.Generator().manual_seed(0))


def test_the_guided_plan_on_the_cpu_is_the_plan_from_before_the_device_option(policy):
    on_cpu = first_plan(policy, "cpu")
    assert isinstance(on_cpu.actions, np.ndarray) and on_cpu.actions.shape == (16, 8)
    np.testing.assert_allclose(on_cpu.actions[[0, 7, 15]], BEFORE, atol=2e-5)
    assert np.array_equal(on_cpu.actions, first_plan(policy, None).actions)
