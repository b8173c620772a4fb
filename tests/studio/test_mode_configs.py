"""composition_modes.json, the mode checkpoints' composition config, in a real episode: with an
attractor and barriers, guidance steps aside in the freeze zone around the named cube, and only
there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from energies.config import load
from energies.zones import box_distance
from studio.eval.conditions import make_planner
from studio.planner import GuidedPlanner
from studio.policies.checkpoint import load_policy
from studio.rollout import EXECUTE, run_episode
from studio.scene import load_named

pytestmark = pytest.mark.usefixtures("one_torch_thread")
ROOT = Path(__file__).resolve().parents[2]
CHECKPOINT = ROOT / "studio" / "policies" / "checkpoints" / "modes_yaw.pt"
# The zone is measured to the perceived box (the axis-aligned box of the cube's pixels, the cube
# yawed, 2 cm voxels); this test measures to an unrotated 5 cm box at the cube's centre, so it
# leaves 2 cm either side.
MARGIN = 0.02


def test_composition_modes_freezes_near_the_named_cube_only():
    config = load(ROOT / "studio" / "eval" / "configs" / "composition_modes.json")
    assert config.freeze is not None
    assert {t.kind for t in config.terms} >= {"collision", "attractor"}
    scene = load_named("clutter_multi_choice", 100)
    named = scene.task.target
    half = {o.name: np.array(o.size) / 2 for o in scene.candidates()}
    policy = load_policy(CHECKPOINT)
    planner = make_planner("semantic+collision", policy, config, None, EXECUTE)
    assert isinstance(planner, GuidedPlanner)
    planner.records = []
    at_replan: list[dict[str, float]] = []  # each cube's box distance to the grasp point
    plan = planner.plan

    def recording(world, *args):
        grasp = world.ee_pose()[0]
        at_replan.append(
            {
                name: box_distance(
                    grasp, world.object_position(name) - h, world.object_position(name) + h
                )
                for name, h in half.items()
            }
        )
        return plan(world, *args)

    planner.plan = recording
    run_episode(scene, 100, policy, planner)
    assert len(at_replan) == len(planner.records) > 1
    frozen = [bool(r.get("frozen")) for r in planner.records]
    assert any(frozen) and not all(frozen)
    inside = [d[named] < config.freeze.enter - MARGIN for d in at_replan]
    outside = [d[named] > config.freeze.exit + MARGIN for d in at_replan]
    assert any(inside) and any(outside)
    for distances, is_frozen in zip(at_replan, frozen, strict=True):
        if distances[named] < config.freeze.enter - MARGIN:
            assert is_frozen, distances
        if distances[named] > config.freeze.exit + MARGIN:
            assert not is_frozen, distances
