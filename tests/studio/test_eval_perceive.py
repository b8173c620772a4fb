"""The evaluation's perception: the named target found in the images, not read from the simulator.

Checked against the simulator's own geometry: the perceived centre lies within 1 cm of the true
cube centre for every colour, its points leave the cloud, the robot's do too, and an occluded
target is reported as unseen rather than guessed.
"""

import numpy as np
import pytest
import torch

from studio.control.rollout import robot_model
from studio.perception.cloud import Region
from studio.perception.perceive import named_colour, perceive
from studio.sim.scene import load_named
from studio.sim.world import World

BOUNDS = Region((0.0, -0.6, 0.0), (1.1, 0.6, 0.8))


def test_named_colour_reads_the_instruction():
    assert named_colour("pick up the Red cube") == "red"
    assert named_colour("pick up the blue cube, not the green one") == "blue"
    assert named_colour("open the top drawer") is None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_perceived_target_is_the_named_cube(seed):
    scene = load_named("multi_choice", seed)
    with World(scene) as world:
        seen = perceive(world, BOUNDS, 0.01, scene.task.instruction)
        truth = world.object_position(scene.task.target)
        others = [world.object_position(o.name) for o in scene.candidates()]
    assert seen.target is not None
    assert np.linalg.norm(seen.target - truth) < 0.01
    # the other candidates are at least 10 cm away: the colour, not luck, picked the cube
    assert min(np.linalg.norm(seen.target - p) for p in others if not np.allclose(p, truth)) > 0.1
    # the target's own points left the obstacle cloud; the other cubes' stayed
    assert np.linalg.norm(seen.points - truth, axis=1).min() > 0.03
    for p in others:
        if not np.allclose(p, truth):
            assert np.linalg.norm(seen.points - p, axis=1).min() < 0.03


def test_no_robot_point_and_no_table_point_in_the_cloud():
    scene = load_named("clutter_pick", 0)
    with World(scene) as world:
        seen = perceive(world, BOUNDS, 0.01, scene.task.instruction)
        q, finger = world.joint_state()
    robot = robot_model(scene)
    state = robot.forward(torch.tensor(q[None], dtype=torch.float32), torch.tensor([finger]))
    centres, radii = state.sphere_centres[0].numpy(), robot.sphere_radii.numpy()
    gaps = np.linalg.norm(seen.points[:, None] - centres[None], axis=-1) - radii[None]
    assert gaps.min() > 0.01  # nothing on the arm's surface
    assert seen.points[:, 2].min() > 0.0  # the table top is not an obstacle of the field
    assert len(seen.points) > 200  # the posts and the crate are there


def test_occluded_target_is_unseen():
    scene = load_named("shelf_reach", 0)  # the cube sits under the shelf board, out of view
    with World(scene) as world:
        seen = perceive(world, BOUNDS, 0.01, scene.task.instruction)
    assert seen.target is None and seen.target_pixels == 0
