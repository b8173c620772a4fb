"""The demonstrator's approach styles: the distribution's statistics, and styled episodes that
succeed in real PyBullet physics."""

from __future__ import annotations

import math
import random
from collections import Counter

import numpy as np
import pytest
import torch

from studio.policies.demos import demo_scene
from studio.sim.expert import (
    GRASP_FACES,
    HOVERS,
    LATERAL,
    SPEEDS,
    YAW_FACES,
    InverseKinematics,
    demonstrate,
    draw_style,
)
from studio.sim.scene import load_named
from studio.sim.world import World

DRAWS = 2000


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_style_distribution_spans_its_documented_ranges() -> None:
    rng = random.Random(0)
    task = load_named("single_pick").task
    styles = [draw_style(rng, task) for _ in range(DRAWS)]
    heights = [s.transit_height for s in styles]
    assert min(heights) < 0.13 and max(heights) > 0.42
    assert all(0.10 <= h <= 0.45 for h in heights)
    lateral = [s.lateral for s in styles]
    assert min(lateral) < -0.9 * LATERAL and max(lateral) > 0.9 * LATERAL
    speeds = [s.speed for s in styles]
    assert SPEEDS[0] <= min(speeds) < 0.75 and 1.25 < max(speeds) <= SPEEDS[1]
    hovers = [s.hover for s in styles]
    assert HOVERS[0] <= min(hovers) < 0.05 and 0.45 < max(hovers) <= HOVERS[1]
    faces = Counter(s.yaw_face for s in styles)
    assert set(faces) == set(YAW_FACES)
    assert min(faces.values()) > DRAWS / len(YAW_FACES) * 0.8
    assert {s.approach for s in styles} == {"top"}  # a pick on an open table
    assert {s.drawer for s in styles} == {""}


def test_drawers_balanced_within_a_binomial_99_percent_band() -> None:
    rng = random.Random(1)
    task = load_named("drawer").task
    top = sum(draw_style(rng, task).drawer == "top" for _ in range(DRAWS))
    half_width = 2.576 * math.sqrt(DRAWS * 0.25)
    assert abs(top - DRAWS / 2) <= half_width, top


def test_reach_tasks_also_approach_from_the_front_and_covered_ones_always() -> None:
    rng = random.Random(2)
    task = load_named("shelf_reach").task
    approaches = Counter(draw_style(rng, task).approach for _ in range(400))
    assert 150 < approaches["front"] < 250 and approaches["top"] > 150
    assert all(draw_style(rng, task, covered=True).approach == "front" for _ in range(50))


@pytest.mark.parametrize(
    ("scene", "seed"),
    [("single_pick", 0), ("single_pick", 2), ("single_pick", 4), ("drawer", 0), ("drawer", 7)],
)
def test_styled_episode_completes_its_task(scene: str, seed: int) -> None:
    rng = random.Random(seed)
    with World(load_named(scene, seed)) as world:
        style = draw_style(rng, world.scene.task)
        demo = demonstrate(world, rng, InverseKinematics(), lambda _: np.zeros(1), style=style)
    assert demo.success, (scene, seed, style)
    if scene == "drawer":
        assert demo.choice == style.drawer


@pytest.mark.slow  # the expert generates whole demonstration episodes
def test_generate_with_styles_is_opt_in() -> None:
    """The default data is the shipped checkpoint's (no style drawn); styles=True changes it."""
    from studio.policies.demos import generate

    plain = generate({"single_pick": 2}, seed=3, workers=1)
    again = generate({"single_pick": 2}, seed=3, workers=1, styles=False)
    styled = generate({"single_pick": 2}, seed=3, workers=1, styles=True)
    np.testing.assert_array_equal(plain.chunks, again.chunks)
    # With start jitter and joint noise some episodes fail, styled or not (generate drops them).
    assert styled.episodes + styled.failed == 2 and styled.episodes >= 1
    assert plain.chunks.shape != styled.chunks.shape or not np.allclose(plain.chunks, styled.chunks)


def test_nearest_grasp_faces_draw_only_the_nearest_face() -> None:
    rng = random.Random(0)
    task = load_named("single_pick").task
    styles = [draw_style(rng, task, faces=GRASP_FACES["nearest"]) for _ in range(200)]
    assert {s.yaw_face for s in styles} == {0}
    assert GRASP_FACES["all"] == YAW_FACES


def _wrist_turn(demo) -> float:
    """Degrees the hand turns about z from the first action to the first closing one."""
    import torch

    from energies.robot import Panda

    actions = torch.as_tensor(demo.actions, dtype=torch.float64)
    closing = int(np.argmax(demo.actions[:, 7] < demo.actions[0, 7] - 1e-3))
    rot = Panda(dtype=torch.float64).forward(actions[[0, closing], :7]).ee_rot
    yaw = torch.atan2(rot[:, 1, 0], rot[:, 0, 0])
    return abs(math.degrees(math.remainder(float(yaw[1] - yaw[0]), 2 * math.pi)))


@pytest.mark.slow  # the expert generates whole demonstration episodes
def test_generated_demonstrations_grasp_the_faces_they_are_given() -> None:
    """Real physics: with the nearest face the wrist turns at most 45° (plus the cube's yaw and
    the start jitter) before it grasps; with all four some episode turns a quarter or more."""
    from studio.policies.demos import _one

    nearest = [_one(("single_pick", seed, True, "nearest")) for seed in range(3)]
    assert all(d.success for d in nearest)
    assert max(_wrist_turn(d) for d in nearest) < 60
    every = [_one(("single_pick", seed, True, "all")) for seed in range(3, 9)]
    assert max(_wrist_turn(d) for d in every if d.success) > 70


@pytest.mark.slow  # the expert generates whole demonstration episodes
def test_generated_chunks_carry_their_episodes_mode() -> None:
    """Each chunk's mode is its episode's: the slot of the cube picked (multi_choice: the
    candidate's index in the scene) or the drawer opened, and the index of the face drawn."""
    from studio.policies.demos import _one, chunks_of, generate

    mix = {"multi_choice": 3, "drawer": 2}
    data = generate(mix, seed=5, workers=1, styles=True)
    assert data.modes is not None and data.modes.shape == (len(data.chunks), 2)
    expected = []
    for name, count in mix.items():
        for k in range(count):
            demo = _one((name, 5 * 100_000 + k, True, "all"))
            if not demo.success:
                continue
            names = [o.name for o in load_named(name, demo.seed).candidates()]
            slot = (
                ("top", "bottom").index(demo.choice)
                if name == "drawer"
                else names.index(demo.choice)
            )
            face = 0 if name == "drawer" else demo.face
            assert demo.slot == slot
            expected.append(np.tile([slot, YAW_FACES.index(face)], (len(chunks_of(demo)[0]), 1)))
    np.testing.assert_array_equal(data.modes, np.concatenate(expected))


@pytest.mark.slow  # the expert generates whole demonstration episodes
def test_reach_demonstrations_come_from_the_front_and_hold_the_hand_at_the_cube() -> None:
    """Real physics, single_pick's table as a reach ("reach:single_pick"): every episode comes
    in from the front (a top-down reach would be a pick's approach without the grasp); seeds 0,
    1 and 10 end with the grasp frame within the task's tolerance of the cube, pitched about
    FRONT_PITCH below horizontal (the grasp axis' z near −sin 0.6; a top-down hand's is −1),
    and their chunks carry the mode FRONT."""
    from studio.policies.demos import _one, generate
    from studio.policies.modes import FRONT
    from studio.sim.expert import FRONT_PITCH

    demos = {seed: _one(("reach:single_pick", seed, True, "all")) for seed in (0, 1, 10)}
    robot = InverseKinematics().robot
    for seed, demo in demos.items():
        assert demo.front and demo.success, seed
        with World(demo_scene("reach:single_pick", seed)) as world:
            cube = world.object_position("red_cube")
        final = robot.forward(torch.as_tensor(demo.actions[-1:, :7], dtype=torch.float64))
        assert float(np.linalg.norm(final.ee_pos[0].numpy() - cube)) < 0.03, seed
        # pitched down about FRONT_PITCH (the step-wise IK gives up a little orientation for
        # position near the joint limits): far from straight down
        axis_z = float(final.ee_rot[0, 2, 2])
        assert -math.sin(FRONT_PITCH) - 0.15 < axis_z < -math.sin(FRONT_PITCH) + 0.15, seed
    data = generate({"reach:single_pick": 2}, seed=0, workers=1, styles=True)
    assert data.modes is not None
    np.testing.assert_array_equal(data.modes, np.tile([0, FRONT], (len(data.modes), 1)))
    assert len(data.modes) == len(demos[0].actions) + len(demos[1].actions)


def test_family_demonstrations_never_draw_an_evaluated_layout() -> None:
    """A scene family's demonstration seeds start at FAMILY_DEMO_SEEDS, past the reported
    (0-99) and calibration (1000-9999) seeds, for the largest mix a seed's block holds; a shipped
    scene's keep the bundled checkpoint's seeds (seed * 100000 + k)."""
    from studio.policies.demos import FAMILY_DEMO_SEEDS, SUPPORT_MIX, episode_seeds

    for seed in (0, 1):
        seeds = episode_seeds(SUPPORT_MIX, 10_000, seed)
        assert seeds[0] == seed * 100_000 + FAMILY_DEMO_SEEDS
        assert min(seeds) >= 10_000 and max(seeds) < (seed + 1) * 100_000
        assert episode_seeds("single_pick", 3, seed) == range(seed * 100_000, seed * 100_000 + 3)
        assert episode_seeds("reach:single_pick", 3, seed)[0] == seed * 100_000
