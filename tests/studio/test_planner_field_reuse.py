"""GuidedPlanner rebuilds its distance field only when the perceived obstacle cloud changed: a
re-plan of an unchanged scene skips the distance transform and plans exactly what a fresh planner
plans."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder
from energies.config import load
from energies.field import VoxelDistanceField
from studio.control.planner import GuidedPlanner
from studio.control.rollout import robot_model
from studio.eval.conditions import condition_config
from studio.eval.experiments import CONFIG_DIR
from studio.policies.checkpoint import UNCONDITIONED, load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import World


@pytest.fixture(scope="module")
def policy():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    # the unconditioned MLP: a mode policy's planner also carries the mode it keeps from its
    # first plan (tests/studio/test_first_mode.py), so a fresh one would plan another chunk
    yield load_policy(UNCONDITIONED)
    torch.set_num_threads(threads)


def test_a_replan_of_an_unchanged_scene_reuses_the_field_and_plans_the_same(policy, monkeypatch):
    transforms: list[int] = []  # distance transforms run, counted where they run
    from_occupancy = VoxelDistanceField.from_occupancy

    def counted(*args, **kwargs):
        transforms.append(1)
        return from_occupancy(*args, **kwargs)

    monkeypatch.setattr(VoxelDistanceField, "from_occupancy", counted)
    scene = load_named("clutter_pick", 0)
    config = condition_config(load(CONFIG_DIR / "collision.json"), "full")
    planner = GuidedPlanner(policy, config)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot_model(scene), policy.unnormalizer(context))
        first = planner.plan(world, context, decoder, torch.Generator().manual_seed(3))
        assert len(transforms) == 1
        again = planner.plan(world, context, decoder, torch.Generator().manual_seed(3))
        assert len(transforms) == 1  # the re-plan ran none
        assert (planner.fields.builds, planner.fields.reuses) == (1, 1)
        fresh = GuidedPlanner(policy, config)
        reference = fresh.plan(world, context, decoder, torch.Generator().manual_seed(3))
        assert fresh.fields.builds == 1 and len(transforms) == 2
    assert np.array_equal(again.actions, reference.actions)
    assert np.array_equal(first.actions, reference.actions)
