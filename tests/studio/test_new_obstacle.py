"""A committed mode choice re-opens when an obstacle turns up where none was seen
(studio.control.mode_choice.NewObstacles), and only then."""

from __future__ import annotations

import numpy as np
import pytest

from studio.configs import default_config
from studio.control.mode_choice import NEW_OBSTACLE_REACH, NewObstacles, half_turn
from studio.control.planner import GuidedPlanner
from studio.control.rollout import run_episode
from studio.eval.conditions import condition_config
from studio.policies.checkpoint import load_policy
from studio.sim.scene import load_named

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _grid(*voxels: tuple[int, int, int]) -> np.ndarray:
    grid = np.zeros((16, 16, 16), dtype=bool)
    for v in voxels:
        grid[v] = True
    return grid


def test_a_voxel_within_reach_of_one_seen_is_not_new_and_one_beyond_is() -> None:
    obstacles = NewObstacles()
    obstacles.start(_grid((5, 5, 5)))
    reach = NEW_OBSTACLE_REACH
    assert not obstacles.seen(_grid((5, 5, 5)))
    assert not obstacles.seen(_grid((5 + reach, 5 - reach, 5 + reach)))  # a Chebyshev step each
    assert obstacles.seen(_grid((5 + reach + 1, 5, 5)))
    assert not obstacles.seen(_grid((5 + reach + 1, 5, 5)))  # seen now
    # What is seen grows: a voxel within reach of the new one is not new either.
    assert not obstacles.seen(_grid((5 + 2 * reach + 1, 5, 5)))


def test_no_obstacle_is_never_new_and_a_choice_made_among_none_sees_the_first() -> None:
    obstacles = NewObstacles()
    assert not obstacles.seen(None) and not obstacles.seen(_grid())
    obstacles.start(None)
    assert obstacles.seen(_grid((0, 0, 0)))
    obstacles.start(_grid((0, 0, 0)))  # start forgets what was seen before
    assert obstacles.seen(_grid((9, 9, 9)))


def test_the_half_turn_twin_is_the_face_two_quarter_turns_on_and_a_front_reach_has_none() -> None:
    assert [half_turn((1, face)) for face in range(4)] == [(1, 2), (1, 3), (1, 0), (1, 1)]
    assert half_turn((0, 4)) is None


def _episode(task: str, seed: int) -> list[tuple[tuple[int, int], dict]]:
    """The bundled policy's `full` episode with the task's default config: each guided choice's
    mode and look-ahead scores (empty where the choice was kept without imagining)."""
    policy = load_policy()
    config = condition_config(default_config(task, conditioned=True), "full")
    planner = GuidedPlanner(policy, config)
    assert planner.modes.settings.keep_below == float("inf")  # the bundled policy commits
    run_episode(load_named(task, seed), seed, policy, planner=planner)
    return planner.modes.history


def test_the_intruder_re_opens_the_choice_once() -> None:
    """dynamic calibration seed 100: the intruder is out of the scene at the first re-plan and in
    it from the second; the second imagines every mode again but the first choice's half-turn
    twin, the later ones nothing."""
    history = _episode("dynamic", 100)
    first, scores = history[0][0], [s for _, s in history]
    assert len(scores) > 3 and len(scores[0]) > 1
    assert set(scores[1]) == set(scores[0]) - {half_turn(first)}
    assert history[1][0] != half_turn(first)
    assert scores[2:] == [{}] * (len(scores) - 2)


def test_a_static_scene_never_re_opens_the_choice() -> None:
    """clutter_pick calibration seed 100: the arm hides and shows parts of the obstacles as it
    moves, next to parts already seen; nothing after the first choice is imagined."""
    scores = [s for _, s in _episode("clutter_pick", 100)]
    assert len(scores) > 3 and len(scores[0]) > 1
    assert scores[1:] == [{}] * (len(scores) - 1)
