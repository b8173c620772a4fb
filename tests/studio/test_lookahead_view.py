"""The Look-ahead view shows what chose: the planner's own imagined futures and energies, the
chosen mode highlighted, and the preview's mode is the one the rollout's first re-plan takes."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder
from energies.decoders import Unnormalizer
from studio.app.lookahead_view import (
    HIGH_COLOUR,
    LOW_COLOUR,
    NOTHING,
    UNSCORED_COLOUR,
    LookaheadView,
    energy_colours,
    imagined_paths,
    lookahead_text,
)
from studio.app.preview_mode import planned_mode
from studio.control.imagination import Imagined
from studio.control.mode_choice import TIE, modes_of
from studio.control.rollout import EXECUTE, robot_model, run_episode
from studio.eval.conditions import make_planner
from studio.eval.experiments import default_config
from studio.policies.checkpoint import BUNDLED, load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import World

pytestmark = pytest.mark.usefixtures("one_torch_thread")

# a reach with the front face among the modes, and picks among three cubes (one in clutter)
CASES = [
    ("modes_reach.pt", "shelf_reach", 0),
    ("modes_mlp.pt", "multi_choice", 3),
    ("modes_mlp.pt", "clutter_multi_choice", 1),
]


@pytest.mark.parametrize(("checkpoint", "scene_name", "seed"), CASES)
def test_the_preview_and_the_rollouts_first_replan_agree_on_the_mode_and_its_lookahead(
    checkpoint, scene_name, seed
):
    policy = load_policy(BUNDLED.with_name(checkpoint))
    config = default_config(scene_name, conditioned=True)
    scene = load_named(scene_name, seed)
    robot = robot_model(scene)
    with World(scene) as world:  # the studio's world at the scene's start
        context = policy.prepare(observe(world))
        planned = planned_mode(policy, world, config, robot, context, seed)
        options = modes_of(world, policy.knows_front)
    view = planned.view
    assert planned.mode is not None and planned.scores is not None and view is not None

    # eval's episode of the same scene seed, its first re-plan only
    planner = make_planner("full", policy, config, None, EXECUTE)
    result = run_episode(scene, seed, policy, planner, max_replans=1)
    chosen, scores = planner.modes.history[0]
    assert planned.mode == chosen and result.modes == [{"step": 0, "mode": list(chosen)}]
    assert planned.scores == scores
    assert planner.modes.imagined is not None
    modes, imagined = planner.modes.imagined
    assert modes == options

    # the view's energies are the chooser's, its paths the chooser's imagined chunks through FK
    np.testing.assert_array_equal(view.energies, [scores[m] for m in options])
    assert view.labels[view.chosen] == _label(chosen) and view.kind == "mode"
    assert view.energies[view.chosen] <= view.energies.min() + TIE  # a first choice is a lowest
    decoder = JointPositionDecoder(robot, Unnormalizer("mean_std", [0.0] * 8, [1.0] * 8))
    count, rows, horizon, _ = imagined.chunks.shape
    samples = imagined.samples
    assert view.paths.shape == (len(options), samples, (count - 1) * EXECUTE + horizon, 3)
    with torch.no_grad():
        ee = decoder(imagined.chunks.reshape(-1, horizon, 8).double()).ee_pos
    ee = ee.reshape(count, rows, horizon, 3).numpy()
    for g in (0, view.chosen, len(options) - 1):
        for k in (0, samples - 1):
            row = g * samples + k
            expected = np.concatenate([*ee[:-1, row, :EXECUTE], ee[-1, row]])
            np.testing.assert_allclose(view.paths[g, k], expected, rtol=0, atol=1e-6)
    # different modes lead to different places (the paths are no copy of one another)
    assert np.abs(view.paths[0] - view.paths[-1]).max() > 0.05


def _label(mode) -> str:
    from studio.app.lookahead_view import mode_label

    return mode_label(mode)


def test_the_path_is_each_chunks_executed_part_then_the_last_chunk_whole():
    """Three chunks of 16 waypoints: the path is 8 + 8 + 16 grasp positions, in chunk order."""
    robot = robot_model(load_named("single_pick", 0))
    generator = torch.Generator().manual_seed(0)
    chunks = 0.3 * torch.randn((3, 2, 16, 8), generator=generator)  # 2 groups × 1 sample
    imagined = Imagined(chunks, torch.tensor([1.0, 2.0]), samples=1, execute=8)
    paths = imagined_paths(imagined, robot)
    assert paths.shape == (2, 1, 32, 3)
    ee = robot.forward(chunks[..., :7].reshape(-1, 7).double()).ee_pos.reshape(3, 2, 16, 3)
    np.testing.assert_allclose(paths[1, 0, 8:16], ee[1, 1, :8].numpy(), atol=1e-9)
    np.testing.assert_allclose(paths[1, 0, 16:], ee[2, 1].numpy(), atol=1e-9)


def test_colours_run_from_green_at_the_lowest_to_red_at_the_highest():
    colours = energy_colours(np.array([10.0, 30.0, 20.0, np.inf]))
    assert colours[0].tolist() == list(LOW_COLOUR) and colours[1].tolist() == list(HIGH_COLOUR)
    middle = np.round((np.array(LOW_COLOUR) + HIGH_COLOUR) / 2).astype(int)
    assert colours[2].tolist() == middle.tolist() and colours[3].tolist() == list(UNSCORED_COLOUR)
    assert energy_colours(np.array([5.0, 5.0])).tolist() == [list(LOW_COLOUR)] * 2


def test_the_list_marks_the_chosen_one_and_says_when_it_was_kept():
    def view(chosen: int) -> LookaheadView:
        return LookaheadView(
            "mode", ("slot 0, face 0", "slot 1, front"), np.zeros((2, 1, 2, 3)),
            np.array([12.5, 3.25]), chosen, 6,
        )  # fmt: skip

    text = lookahead_text(view(1))
    assert "- slot 0, face 0: 12.50" in text and "- **slot 1, front: 3.25 (chosen)**" in text
    assert "kept" not in text
    kept = lookahead_text(view(0))
    assert "- **slot 0, face 0: 12.50 (chosen)**" in kept and "kept" in kept
    assert lookahead_text(None) == NOTHING
