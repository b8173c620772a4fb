"""studio.configs.placed_config: a shipped config with eval's run-time inputs put in place."""

from __future__ import annotations

import numpy as np

from energies.config import AttractorTerm, DemoPathTerm, OrientationTerm
from studio.configs import default_config, placed_config
from studio.eval.experiments import recording_path
from studio.sim.scene import load_named
from studio.sim.world import World
from studio.wrist.path import load as load_wrist_path


def test_the_attractor_and_orientation_go_on_the_scenes_target_as_the_world_has_it():
    scene = load_named("multi_choice", 3)
    placed = placed_config(default_config("multi_choice"), scene)
    with World(scene) as world:
        target = world.object_position(scene.task.target)  # the simulator's, at the start
    semantic = [t for t in placed.terms if isinstance(t, (AttractorTerm, OrientationTerm))]
    assert len(semantic) == 2
    for term in semantic:
        np.testing.assert_allclose(term.target, target, atol=1e-6)


def test_the_drawer_imitates_its_recording_moved_with_the_cabinet():
    scene = load_named("drawer", 4)
    placed = placed_config(default_config("drawer"), scene)
    (demo,) = [t for t in placed.terms if isinstance(t, DemoPathTerm)]
    recording = load_wrist_path(recording_path("drawer", scene.task.drawer))
    assert recording.anchor is not None and recording.anchor_position is not None
    with World(scene) as world:  # where eval's planner places it: by the anchor in the world
        expected = recording.placed(world.object_position(recording.anchor))
    np.testing.assert_allclose(np.array(demo.path), expected, atol=1e-9)
    moved = np.asarray(scene.object(recording.anchor).position) - recording.anchor_position
    assert np.linalg.norm(moved) > 1e-3  # the seed moved the cabinet: the placement is seen
    assert demo.timestamps is not None and len(demo.timestamps) == len(expected)
    assert demo.name == f"demo:drawer_{scene.task.drawer}"


def test_a_config_that_reads_nothing_from_the_run_is_unchanged():
    config = default_config("clutter_pick")
    assert placed_config(config, load_named("clutter_pick", 2)) == config
