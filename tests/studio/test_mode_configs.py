"""composition_modes.json, the mode checkpoints' composition config, in a real episode: with an
attractor and barriers, guidance steps aside in the freeze zone around the named cube, and only
there."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from energies.config import load
from energies.zones import box_distance
from studio.control.planner import GuidedPlanner
from studio.control.rollout import EXECUTE, run_episode
from studio.eval.conditions import make_planner
from studio.policies.checkpoint import load_policy
from studio.sim.scene import load_named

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
    half = np.array(next(o.size for o in scene.objects if o.name == named)) / 2
    policy = load_policy(CHECKPOINT)
    planner = make_planner("semantic+collision", policy, config, None, EXECUTE)
    assert isinstance(planner, GuidedPlanner)
    planner.records = []
    at_replan: list[float] = []  # the grasp point's distance to the named cube's box
    plan = planner.plan

    def recording(world, *args):
        centre = world.object_position(named)
        at_replan.append(box_distance(world.ee_pose()[0], centre - half, centre + half))
        return plan(world, *args)

    planner.plan = recording
    run_episode(scene, 100, policy, planner)
    assert len(at_replan) == len(planner.records) > 1
    frozen = [bool(r.get("frozen")) for r in planner.records]
    assert any(frozen) and not all(frozen)
    inside = [d < config.freeze.enter - MARGIN for d in at_replan]
    outside = [d > config.freeze.exit + MARGIN for d in at_replan]
    assert any(inside) and any(outside)
    for distance, is_inside, is_outside, is_frozen in zip(
        at_replan, inside, outside, frozen, strict=True
    ):
        if is_inside:
            assert is_frozen, distance
        if is_outside:
            assert not is_frozen, distance
