"""Mode-conditioned policies (studio.policies.modes) and the choice of an episode's mode
(studio.control.mode_choice): one-hot layout, the task's modes, the checkpoint round trip, the
imagined observation against the simulator's own, the look-ahead energy against the guidance
evaluated chunk by chunk, the look-ahead's scored terms, the switching rule and the unguided
draw."""

from __future__ import annotations

from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder, SamplerSettings, sample
from energies.config import build_field, build_guidance
from energies.config import load as load_config
from energies.decoders import Unnormalizer
from energies.guidance import Guidance
from energies.sampler import integrate
from studio.bench import torch_threads
from studio.control.mode_choice import (
    LOOKAHEAD,
    LookaheadSettings,
    ModeChooser,
    draw_mode,
    imagine,
    lookahead_energies,
    modes_of,
    switch_to,
)
from studio.control.planner import GuidedPlanner, table_top
from studio.control.rollout import BasePlanner, robot_model, run_episode
from studio.policies.checkpoint import load_policy, save_policy
from studio.policies.demos import ChunkDataset
from studio.policies.modes import (
    DRAWER_FACE,
    FACES,
    FRONT,
    MODE_SIZE,
    SLOTS,
    mode_weights,
    one_hot,
    task_modes,
)
from studio.policies.network import BasePolicy, FlowMatchingMLP, NetworkShape
from studio.policies.observation import OBSERVATION_DIM, imagined, observe, target_first
from studio.policies.train import TrainSettings, train
from studio.sim.scene import DRAWERS, load_named
from studio.sim.world import CONTROL_HZ, World

pytestmark = pytest.mark.usefixtures("one_torch_thread")
CONFIGS = Path(__file__).resolve().parents[2] / "studio" / "eval" / "configs"


def tiny_conditioned_policy(seed: int = 0, first: bool = False, front: bool = False) -> BasePolicy:
    """A mode-conditioned policy trained for a few iterations on random data (its weights are
    arbitrary; what is tested is the plumbing and the arithmetic around them); with `front`
    some of the data's modes are reaches from the front."""
    rng = np.random.default_rng(seed)
    count = 400
    observations = rng.normal(size=(count, OBSERVATION_DIM)).astype(np.float32)
    chunks = rng.normal(scale=0.1, size=(count, 16, 8)).astype(np.float32)
    modes = np.stack([rng.integers(0, 3, count), rng.integers(0, 5 if front else 4, count)], 1)
    data = ChunkDataset(observations, chunks, 4, 0, modes)
    settings = TrainSettings(iterations=20, batch=32, modes=True, target_first=first, seed=seed)
    policy, _ = train(data, settings)
    return policy


def test_one_hot_puts_slot_then_face_and_zeros_for_no_mode() -> None:
    hot = one_hot(torch.tensor([[2, 1], [-1, 0]]))
    expected = torch.zeros(2, MODE_SIZE)
    expected[0, 2] = expected[0, 4 + 1] = 1.0
    assert torch.equal(hot, expected)


def test_a_front_reach_is_the_last_one_hot_value_and_an_older_size_refuses_it() -> None:
    """FRONT lights the value after the four faces; a one-hot of the size made before FRONT
    (SLOTS + FACES) is the same without that value, and cannot say FRONT."""
    hot = one_hot(torch.tensor([[1, FRONT], [0, 2]]))
    assert MODE_SIZE == SLOTS + FACES + 1
    assert hot[0].nonzero().flatten().tolist() == [1, SLOTS + FACES]
    old = one_hot(torch.tensor([[0, 2]]), SLOTS + FACES)
    assert torch.equal(old[0], hot[1, :-1])
    with pytest.raises(ValueError, match="FRONT"):
        one_hot(torch.tensor([[0, FRONT]]), SLOTS + FACES)
    with pytest.raises(ValueError, match="values"):
        one_hot(torch.tensor([[0, 0]]), 7)


def test_task_modes_are_the_demonstrators_draws() -> None:
    """Picks: every candidate with every face; the drawer: each drawer with its one face; a
    reach, for a policy that knows FRONT, each candidate from the front as well, weighing as
    much as its four top-down faces together (half the reach demonstrations come from the
    front)."""
    assert task_modes("pick", 3) == [(s, f) for s in range(3) for f in range(4)]
    assert task_modes("pick", 3, front=True) == task_modes("pick", 3)
    assert task_modes("drawer", 2) == [(0, DRAWER_FACE), (1, DRAWER_FACE)]
    assert task_modes("reach", 1) == [(0, f) for f in range(4)]
    reach = task_modes("reach", 2, front=True)
    assert reach == [(s, f) for s in range(2) for f in (0, 1, 2, 3, FRONT)]
    weights = mode_weights(reach)
    assert sum(w for m, w in zip(reach, weights, strict=True) if m[1] == FRONT) == pytest.approx(
        0.5
    )
    assert mode_weights(task_modes("pick", 3)) == [1 / 12] * 12


def test_conditioned_checkpoint_round_trip_and_seeded_sampling(tmp_path: Path) -> None:
    """save → load keeps the network and its modes exactly; the mode changes the chunk; the same
    seed and mode give the same chunk; an unconditioned policy refuses a mode."""
    policy = tiny_conditioned_policy()
    path = tmp_path / "modes.pt"
    save_policy(policy, path, {"modes": True})
    again = load_policy(path)
    assert again.conditioned
    observation = np.random.default_rng(1).normal(size=OBSERVATION_DIM)
    chunks = []
    for mode in [(0, 1), (0, 1), (2, 3)]:
        for model in (policy, again):
            context = model.prepare(observation, mode)
            generator = torch.Generator().manual_seed(5)
            chunks.append(
                sample(model, None, None, context, 2, SamplerSettings(), generator).actions
            )
    assert torch.equal(chunks[0], chunks[1]) and torch.equal(chunks[0], chunks[2])
    assert not torch.allclose(chunks[0], chunks[4], atol=1e-4)
    context = again.prepare(observation)
    assert torch.equal(context[0, -again.mode_size :], torch.zeros(again.mode_size))
    assert torch.equal(again.with_mode(context, (2, 3)), again.prepare(observation, (2, 3)))
    plain = BasePolicy(FlowMatchingMLP(NetworkShape()))
    with pytest.raises(ValueError, match="takes no mode"):
        plain.prepare(np.zeros(OBSERVATION_DIM), (0, 0))


def test_target_first_moves_the_mode_object_into_the_first_place() -> None:
    """In multi_choice the mode's cube's nine values trade places with the first cube's, as read
    from the simulator; in the drawer task the bottom handle's with the top one's; slot 0 or no
    mode leaves the row; applied twice gives the observation back."""
    with World(load_named("multi_choice", 0)) as world:
        pick = torch.as_tensor(observe(world))
    with World(load_named("drawer", 0)) as world:
        drawer = torch.as_tensor(observe(world))
        ee, _ = world.ee_pose()
        bottom = np.concatenate(
            [world.handle_position("bottom"), world.handle_position("bottom") - ee]
        )
    rows = torch.stack([pick, pick, pick, drawer, drawer])
    slots = torch.tensor([2, 0, -1, 1, 0])
    moved = target_first(rows, slots)
    assert torch.equal(moved[0, 14:23], pick[32:41]) and torch.equal(moved[0, 32:41], pick[14:23])
    assert torch.equal(moved[0, 23:32], pick[23:32]) and torch.equal(moved[0, :14], pick[:14])
    assert (
        torch.equal(moved[1], pick)
        and torch.equal(moved[2], pick)
        and torch.equal(moved[4], drawer)
    )
    assert np.allclose(moved[3, 50:56].numpy(), bottom, atol=1e-5)
    assert torch.equal(moved[3, 56:62], drawer[50:56]) and torch.equal(
        moved[3, 14:50], drawer[14:50]
    )
    assert torch.equal(target_first(moved, slots), rows)


def test_target_first_policy_reads_its_mode_object_first(tmp_path: Path) -> None:
    """A target-first policy's context for mode (2, f) holds cube 2 where cube 0 was, normalised;
    raw_observation gives the scene's own order back; with_mode re-orders; the look-ahead's first
    chunk of each mode is the chunk sampled from prepare(observation, mode) with the same noise;
    the checkpoint keeps the flag; a target-first policy without modes is refused."""
    policy = tiny_conditioned_policy(3, first=True)
    path = tmp_path / "first.pt"
    save_policy(policy, path, {})
    again = load_policy(path)
    assert again.target_first
    scene = load_named("multi_choice", 0)
    with World(scene) as world:
        observation = torch.as_tensor(observe(world))
    mean, std = again.observation_mean, again.observation_std
    context = again.prepare(observation, (2, 1))
    assert torch.allclose(context[0, 14:23], (observation[32:41] - mean[14:23]) / std[14:23])
    assert torch.allclose(again.raw_observation(context)[0], observation, atol=1e-5)
    assert torch.allclose(
        again.with_mode(context, (1, 3)), again.prepare(observation, (1, 3)), atol=1e-5
    )
    assert torch.allclose(again.with_mode(context, None), again.prepare(observation), atol=1e-5)
    modes = [(0, 0), (2, 1)]
    settings = LookaheadSettings(chunks=1, samples=1)
    chunks = imagine(
        again, robot_model(scene), context, modes, torch.Generator().manual_seed(4), settings
    )
    noise = torch.randn((1, 16, 8), generator=torch.Generator().manual_seed(4))
    for row, mode in enumerate(modes):
        told = again.prepare(observation, mode)
        clean = integrate(again, noise, again.spec.default_steps, told)
        assert torch.allclose(chunks[0, row], again.to_robot(clean[0], told), atol=1e-5), mode
    with pytest.raises(ValueError, match="needs"):
        BasePolicy(FlowMatchingMLP(NetworkShape()), target_first=True)


def test_imagined_observation_matches_the_simulators_own() -> None:
    """Set the arm to q in the simulator and observe: imagined() from the start observation gives
    the same joints, finger, grasp frame and object offsets (velocity is given, not read)."""
    robot = robot_model(load_named("multi_choice", 0))
    with World(load_named("multi_choice", 0)) as world:
        start = torch.as_tensor(observe(world))[None]
        q = np.asarray(world.scene.start_q) + [0.3, -0.2, 0.1, 0.25, -0.1, 0.2, 0.4]
        world.set_configuration(q, 0.02)
        after = torch.as_tensor(observe(world))
    ee = robot.forward(torch.as_tensor(q[None], dtype=torch.float32)).ee_pos
    guess = imagined(
        start,
        torch.as_tensor(q[None], dtype=torch.float32),
        torch.tensor([0.02]),
        ee,
        after[None, 11:14],
    )
    assert torch.allclose(guess[0], after, atol=2e-4), (guess[0] - after).abs().max()


def test_lookahead_energy_is_the_guidance_summed_over_the_imagined_chunks() -> None:
    """The imagined chunks chain (each starts where the last executed target left the arm); one
    mode listed twice gets the same rollouts (shared noise); a mode's look-ahead energy is the
    guidance evaluated on each of its chunks, summed, averaged over its rollouts."""
    policy = tiny_conditioned_policy(2)
    scene = load_named("clutter_pick", 0)
    robot = robot_model(scene)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        settings = LookaheadSettings(chunks=3, execute=8, samples=2)
        modes = [(0, 0), (0, 2), (0, 0)]
        generator = torch.Generator().manual_seed(0)
        chunks = imagine(policy, robot, context, modes, generator, settings)
        config = load_config(CONFIGS / "collision.json")
        obstacles = [o for o in scene.objects if o.role == "obstacle"]
        points = np.stack([world.object_position(o.name) for o in obstacles])
        guidance = build_guidance(config, build_field(config, points), table_top(world))
    assert chunks.shape == (3, 6, 16, 8)
    assert torch.equal(chunks[:, 0:2], chunks[:, 4:6])  # the same mode, the same noise
    assert not torch.allclose(chunks[:, 0:2], chunks[:, 2:4])  # another mode, another chunk
    # chunk 2 of mode (0, 2), rollout 1, recomputed by hand: the observation after the 8
    # executed targets of chunk 1, the second noise draw of the second chunk
    replay = torch.Generator().manual_seed(0)
    torch.randn((2, 16, 8), generator=replay)
    noise = torch.randn((2, 16, 8), generator=replay)[1:2]
    last = chunks[0, 3, 6:8]
    ee = robot.forward(last[:, :7]).ee_pos
    after = imagined(policy.raw_observation(context), last[1:, :7], last[1:, 7], ee[1:],
                     (ee[1:] - ee[:1]) * CONTROL_HZ)  # fmt: skip
    conditioned = policy.with_mode(policy.prepare(after[0].numpy()), (0, 2))
    clean = integrate(policy, noise, policy.spec.default_steps, conditioned)
    by_hand = policy.to_robot(clean[0], conditioned)
    assert torch.allclose(chunks[1, 3], by_hand, atol=1e-5)
    decoder = JointPositionDecoder(robot, Unnormalizer("mean_std", [0.0] * 8, [1.0] * 8))
    by_row = torch.stack([guidance(decoder(chunks[j])).total for j in range(3)]).sum(0)
    expected = by_row.reshape(3, 2).mean(1)
    got = lookahead_energies(chunks, robot, guidance, samples=2)
    assert torch.allclose(got, expected, rtol=1e-5)
    assert expected.min() > 0  # the obstacles are within the barriers of some imagined waypoint


def test_switching_rule_keeps_the_mode_unless_another_is_much_lower() -> None:
    a, b, c = (0, 0), (0, 1), (1, 0)
    assert sorted(switch_to(None, {a: 0.0, b: 0.0, c: 3.0}, 0.5)) == [a, b]  # first: the tied best
    assert switch_to(a, {a: 1.0, b: 0.6}, 0.5) is None  # not below half of the current
    assert switch_to(a, {a: 1.0, b: 0.4}, 0.5) == [b]
    assert switch_to(a, {a: 0.0, b: 0.0}, 0.5) is None  # a tie keeps the current mode
    assert switch_to(a, {a: float("inf"), b: 5.0}, 0.5) == [b]
    assert switch_to(c, {a: 1.0, b: 1.0}, 0.5) == [a, b]  # the current one is no longer scored


def test_a_mode_scoring_under_the_keep_floor_is_kept() -> None:
    a, b = (0, 0), (0, 1)
    assert switch_to(a, {a: 2.0, b: 0.0}, 0.5, keep_below=10.0) is None  # far below, still kept
    assert switch_to(a, {a: 10.0, b: 0.0}, 0.5, keep_below=10.0) is None  # at the floor: kept
    assert switch_to(a, {a: 10.5, b: 0.0}, 0.5, keep_below=10.0) == [b]
    assert switch_to(a, {a: 10.5, b: 6.0}, 0.5, keep_below=10.0) is None  # the ratio still holds
    assert switch_to(a, {a: float("inf"), b: 5.0}, 0.5, keep_below=10.0) == [b]
    assert sorted(switch_to(None, {a: 3.0, b: 3.0}, 0.5, keep_below=10.0)) == [a, b]  # first
    with pytest.raises(ValueError, match="keep_below"):
        LookaheadSettings(keep_below=-1.0)


def test_unguided_mode_is_drawn_uniformly_once_and_kept() -> None:
    """The drawn mode is uniform over the task's modes (chi-square, 12 modes, 1200 draws) and a
    chooser keeps its first draw."""
    generator = torch.Generator().manual_seed(0)
    modes = task_modes("pick", 3)
    drawn = [draw_mode(modes, generator) for _ in range(1200)]
    counts = np.array([drawn.count(m) for m in modes])
    chi2 = ((counts - 100) ** 2 / 100).sum()
    assert chi2 < 31.3, chi2  # the 99.9% point of chi-square with 11 degrees of freedom
    with World(load_named("multi_choice", 0)) as world:
        chooser = ModeChooser()
        first = chooser.drawn(world, generator)
        assert all(chooser.drawn(world, generator) == first for _ in range(5))
        assert first in task_modes("pick", 3)


def test_the_drawer_the_instruction_names_is_the_only_mode_and_needs_no_lookahead() -> None:
    """A drawer task's instruction names its drawer, whose slot is the mode's (top 0, bottom 1):
    the unguided draw and the guided choice both give that mode, and the guided choice imagines
    nothing, having nothing to choose between."""
    policy = tiny_conditioned_policy()
    robot = robot_model(load_named("drawer", 0))
    seen = set()
    for seed in range(100, 120):
        scene = load_named("drawer", seed)
        slot = DRAWERS.index(scene.task.drawer)
        seen.add(slot)
        with World(scene) as world:
            assert modes_of(world) == [(slot, DRAWER_FACE)]
            assert ModeChooser().drawn(world, torch.Generator().manual_seed(seed)) == (
                slot,
                DRAWER_FACE,
            )
            chooser = ModeChooser()
            context = policy.prepare(observe(world))
            guidance = Guidance([])  # (nothing is scored)
            generator = torch.Generator().manual_seed(seed)
            before = generator.get_state()
            mode = chooser.chosen(policy, world, context, robot, guidance, generator)
            assert mode == (slot, DRAWER_FACE)
            assert chooser.imagined is None and chooser.history == [(mode, {})]
            assert torch.equal(generator.get_state(), before)  # no imagined rollout drew noise
    assert seen == {0, 1}  # both drawers were named


def test_a_reach_is_drawn_from_the_front_half_the_time() -> None:
    """With FRONT among the modes the unguided draw follows mode_weights: front in half of 1200
    draws (binomial sd 17), the four faces evenly in the other half."""
    generator = torch.Generator().manual_seed(0)
    modes = task_modes("reach", 1, front=True)
    drawn = [draw_mode(modes, generator) for _ in range(1200)]
    assert abs(sum(m[1] == FRONT for m in drawn) - 600) < 60
    faces = np.array([drawn.count((0, f)) for f in range(4)])
    assert ((faces - 150) ** 2 / 150).sum() < 16.3  # chi-square, 3 df, 99.9%


OLD_FORMAT_MODES = 8  # the one-hot size of checkpoints made before FRONT (SLOTS + FACES)


def test_a_policy_reads_its_one_hot_size_from_the_checkpoint(tmp_path: Path) -> None:
    """A network trained on 8-value modes (made before FRONT) keeps them after a round trip, its
    prepared context has OBSERVATION_DIM + 8 values and it cannot be told FRONT; one trained on
    data with reaches from the front has 9 and can, one trained on data without has 8 (the
    network made before FRONT, so that recipe's checkpoint is the same)."""
    rng = np.random.default_rng(0)
    observations = rng.normal(size=(64, OBSERVATION_DIM)).astype(np.float32)
    assert tiny_conditioned_policy().mode_size == OLD_FORMAT_MODES
    now = tiny_conditioned_policy(front=True)
    assert now.mode_size == MODE_SIZE and now.knows_front
    assert now.prepare(observations[0], (0, FRONT)).shape == (1, OBSERVATION_DIM + MODE_SIZE)
    shape = NetworkShape(observation_dim=OBSERVATION_DIM + OLD_FORMAT_MODES, width=32, blocks=1)
    old = BasePolicy(
        FlowMatchingMLP(shape),
        torch.zeros(OBSERVATION_DIM),
        torch.ones(OBSERVATION_DIM),
        modes=True,
        target_first=True,
    )
    path = tmp_path / "old.pt"
    save_policy(old, path, {"modes": True})
    again = load_policy(path)
    assert again.mode_size == OLD_FORMAT_MODES and not again.knows_front
    context = again.prepare(observations[0], (0, 3))
    assert context.shape == (1, OBSERVATION_DIM + OLD_FORMAT_MODES)
    assert context[0, OBSERVATION_DIM:].nonzero().flatten().tolist() == [0, SLOTS + 3]
    with pytest.raises(ValueError, match="FRONT"):
        again.prepare(observations[0], (0, FRONT))


MODES_CHECKPOINT = Path(__file__).resolve().parents[2] / "studio/policies/checkpoints/modes_mlp.pt"


def test_shipped_mode_policy_lifts_the_cube_with_the_face_it_is_told() -> None:
    """The shipped mode-conditioned checkpoint, told two opposite grasp faces (−90° and +90°) in
    one single_pick scene, lifts the cube both times, with the wrist (joint 7) ending over a
    radian and a half apart: it commits to the face instead of blending them."""
    policy = load_policy(MODES_CHECKPOINT)
    assert policy.conditioned
    wrists = []
    for face in (0, 2):
        planner = BasePlanner(policy)
        planner.modes.mode = (0, face)
        scene = load_named("single_pick", 0)
        with World(scene) as world:
            result = run_episode(scene, 0, policy, planner=planner, world=world)
            wrists.append(world.joint_state()[0][6])
        assert result.success, face
    assert abs(wrists[0] - wrists[1]) > 1.5, wrists


REACH_CHECKPOINT = MODES_CHECKPOINT.with_name("modes_reach.pt")


SHELF_SEEDS = range(100, 120)  # calibration seeds: the first 20 of those in docs/results/reach.json


@pytest.mark.slow
def test_guidance_raises_the_reach_policys_safe_reaches_under_the_shelf() -> None:
    """The shipped reach checkpoint in shelf_reach on seeds 100-119: under `full` guidance with
    collision_narrow.json it reaches the cube without touching anything in at least 8 of the 20
    episodes, and in more of them than unguided. On seeds 100-149 (docs/results/reach.json) the
    rates were 0.66 guided and 0.22 unguided: at those rates 7 or fewer of 20 guided has
    probability 0.5% (binomial), and guided no better than unguided 0.2%."""
    from studio.control.rollout import EXECUTE
    from studio.eval.conditions import make_planner

    policy = load_policy(REACH_CHECKPOINT)
    assert policy.knows_front
    config = load_config(CONFIGS / "collision_narrow.json")
    guided, unguided = [], []
    for seed in SHELF_SEEDS:
        planner = make_planner("full", policy, config, None, EXECUTE)
        result = run_episode(load_named("shelf_reach", seed), seed, policy, planner=planner)
        guided.append(result.success and result.safe)
        result = run_episode(load_named("shelf_reach", seed), seed, policy)
        unguided.append(result.success and result.safe)
    assert sum(guided) >= 8 and sum(guided) > sum(unguided), (guided, unguided)


def test_the_lookahead_leaves_the_support_term_unscored() -> None:
    """A guided re-plan scores its look-ahead by the guidance less the support term: in
    no_harm seed 104 (the shipped yaw checkpoint, its first re-plan) the imagined grasp frames
    sink below the table top, which the real arm cannot follow; the chooser's scores are the
    imagined chunks' collision energies, recomputed here with the same noise, while the support
    term would outweigh every mode's collision energy."""
    config = load_config(CONFIGS / "collision_narrow.json")
    assert [t.kind for t in LookaheadSettings().scored(config.terms)] == ["collision"]
    with pytest.raises(ValueError, match="unknown term kinds"):
        LookaheadSettings(unscored=("table",))
    policy = load_policy(MODES_CHECKPOINT.with_name("modes_yaw.pt"))
    scene = load_named("no_harm", 104)
    robot = robot_model(scene)
    planner = GuidedPlanner(policy, config)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot, policy.unnormalizer(context))
        planner.plan(world, context, decoder, torch.Generator().manual_seed(104))
        modes = modes_of(world)
        replay = imagine(policy, robot, context, modes, torch.Generator().manual_seed(104))
        seen = planner._perceive(world)
        field = planner.fields.build(config, planner._obstacles(world, seen))
        terms = planner._terms(world, seen)
        table = table_top(world)
        judge = {
            scored: build_guidance(replace(config, terms=kept), field, table)
            for scored, kept in (("all", terms), ("collision", LOOKAHEAD.scored(terms)))
        }
    samples = LOOKAHEAD.samples
    scores = planner.modes.history[0][1]
    collision = lookahead_energies(replay, robot, judge["collision"], samples)
    assert torch.allclose(torch.tensor([scores[m] for m in modes]), collision, rtol=1e-5)
    support = lookahead_energies(replay, robot, judge["all"], samples) - collision
    assert support.max() > collision.max(), (support, collision)
    ee = robot.forward(replay[..., :7].reshape(-1, 7)).ee_pos
    assert ee[:, 2].min() < table - 0.05  # 5 cm under the table: imagined only


def test_a_mode_scoring_under_a_contacts_energy_is_kept_through_the_episode() -> None:
    """no_harm calibration seed 256 (modes_yaw.pt, `full` with collision_narrow.json): with no
    floor the look-ahead changes face at step 24 on energies of 0.016 against 0; with the default
    floor every change is made away from a mode scoring over it (here none is), and the cube is
    lifted without contact. (With the energies' NumPy loops instead of the C ones, float order
    alone, the run without a floor ends without the cube.)"""
    config = load_config(CONFIGS / "collision_narrow.json")
    policy = load_policy(MODES_CHECKPOINT.with_name("modes_yaw.pt"))
    outcome = {}
    for floor in (0.0, LOOKAHEAD.keep_below):
        planner = GuidedPlanner(policy, config, lookahead=replace(LOOKAHEAD, keep_below=floor))
        with torch_threads(1):  # as eval's workers run: the episode's floats, and so its path
            result = run_episode(load_named("no_harm", 256), 256, policy, planner=planner)
        history = planner.modes.history
        changed_from = [
            scores[before] for (before, _), (after, scores) in pairwise(history) if after != before
        ]
        assert all(own > floor for own in changed_from), changed_from
        outcome[floor] = (result.success, result.safe, changed_from)
    assert min(outcome[0.0][2], default=float("inf")) < 1.0, outcome  # a change on next to nothing
    assert outcome[LOOKAHEAD.keep_below] == (True, True, []), outcome
