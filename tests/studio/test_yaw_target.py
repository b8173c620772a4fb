"""The remaining-turn input of a yaw-target policy (studio.policies.yaw_target): the hand's yaw
against scipy's top-down rotation, the turn against the scripted expert's grasp yaw with the hand
posed by IK and read back from the simulator, the cases without a yaw, and the plumbing through
BasePolicy (the scene's order under target-first, the checkpoint round trip)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import torch
from scipy.spatial.transform import Rotation

from studio.control.rollout import BasePlanner, run_episode
from studio.policies.checkpoint import load_policy, save_policy
from studio.policies.demos import ChunkDataset
from studio.policies.modes import DRAWER_FACE, FACES, FRONT, SLOTS
from studio.policies.network import BasePolicy
from studio.policies.observation import OBSERVATION_DIM, observe, target_first
from studio.policies.train import TrainSettings, train
from studio.policies.yaw_target import START_Q, YAW_SIZE, hand_yaw, yaw_feature
from studio.sim.expert import YAW_FACES, InverseKinematics, grasp_yaw, top_down
from studio.sim.scene import load_named
from studio.sim.world import StepReport, World

pytestmark = pytest.mark.usefixtures("one_torch_thread")
SCENES = Path(__file__).resolve().parents[2] / "scenes"


def turn(feature: torch.Tensor) -> float:
    return math.atan2(float(feature[0]), float(feature[1]))


def test_hand_yaw_is_the_top_down_rotation_yaw() -> None:
    for yaw in (-2.9, -1.0, 0.0, 0.4, 1.6, 3.1):
        matrix = torch.as_tensor(top_down(yaw).as_matrix())[None]
        assert float(hand_yaw(matrix)[0]) == pytest.approx(yaw, abs=1e-9)


def test_every_shipped_scene_starts_where_the_feature_assumes() -> None:
    """ψ₀ is folded about the start pose's hand yaw; every shipped scene starts there."""
    for path in sorted(SCENES.glob("*.json")):
        scene = load_named(path.stem, 0)
        assert np.allclose(scene.start_q, START_Q, atol=1e-6), path.name
        assert scene.robot_yaw == 0.0 and np.allclose(scene.robot_position, 0.0), path.name


def test_the_remaining_turn_is_the_experts_grasp_yaw_minus_the_hands() -> None:
    """multi_choice, three seeds: the hand posed top-down by IK at yaw a above the cubes, the
    turn the feature gives for each cube and face is the expert's grasp yaw (the cube's
    face-aligned yaw nearest a, plus the face's multiple of 90°) minus the hand's yaw as
    PyBullet reports it."""
    ik = InverseKinematics()
    checked = 0
    for seed, yaw in ((100, 0.2), (101, -0.3), (102, 0.05)):
        scene = load_named("multi_choice", seed)
        with World(scene) as world:
            q = ik.solve(np.array([0.45, 0.0, 0.3]), top_down(yaw), np.asarray(scene.start_q))
            world.set_configuration(q, 0.04)
            _, quat = world.ee_pose()
            rotation = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
            matrix = torch.as_tensor(rotation.as_matrix())[None]
            seen = float(hand_yaw(matrix)[0])
            assert seen == pytest.approx(yaw, abs=2e-3)  # IK reached the pose
            observation = torch.as_tensor(observe(world))[None]
            for slot, cube in enumerate(scene.candidates()):
                aligned = grasp_yaw(world_yaw(world, cube.name), seen)
                if abs(math.remainder(aligned - seen, math.pi / 2)) > math.radians(40):
                    continue  # near 45°: the start-pose fold may choose the other neighbour
                for face, multiple in enumerate(YAW_FACES):
                    got = turn(yaw_feature(observation, torch.tensor([[slot, face]]))[0])
                    expected = aligned + multiple * math.pi / 2 - seen
                    assert math.remainder(got - expected, 2 * math.pi) == pytest.approx(
                        0.0, abs=2e-3
                    ), (seed, slot, face)
                    checked += 1
    assert checked >= 24


def world_yaw(world: World, name: str) -> float:
    _, quat = pb.getBasePositionAndOrientation(world.bodies[name], physicsClientId=world.client)
    return pb.getEulerFromQuaternion(quat)[2]


def test_no_yaw_for_a_drawer_a_front_reach_or_no_mode() -> None:
    with World(load_named("multi_choice", 0)) as world:
        pick = torch.as_tensor(observe(world))[None].expand(3, -1)
    with World(load_named("drawer", 0)) as world:
        drawer = torch.as_tensor(observe(world))[None]
    told = torch.tensor([[0, FRONT], [-1, 0], [1, 2]])
    feature = yaw_feature(pick, told)
    assert torch.equal(feature[:2], torch.zeros(2, YAW_SIZE))
    assert float(feature[2].norm()) == pytest.approx(1.0, abs=1e-6)  # a unit (sin, cos)
    assert torch.equal(
        yaw_feature(drawer, torch.tensor([[1, DRAWER_FACE]])), torch.zeros(1, YAW_SIZE)
    )


def test_a_yaw_target_policy_reads_the_scene_order_and_round_trips(tmp_path: Path) -> None:
    """Under target-first the yaw is the told cube's (read before the swap puts it first); the
    input is observation, one-hot, turn; save → load keeps all of it."""
    rng = np.random.default_rng(0)
    with World(load_named("multi_choice", 3)) as world:
        real = observe(world)
    observations = np.repeat(real[None], 200, 0) + rng.normal(scale=0.01, size=(200, 65))
    observations = observations.astype(np.float32)
    chunks = rng.normal(scale=0.1, size=(200, 16, 8)).astype(np.float32)
    modes = np.stack([rng.integers(0, 3, 200), rng.integers(0, 4, 200)], 1)
    data = ChunkDataset(observations, chunks, 2, 0, modes)
    settings = TrainSettings(
        iterations=20, batch=16, modes=True, target_first=True, yaw_target=True
    )
    policy, _ = train(data, settings)
    assert policy.network.shape.observation_dim == OBSERVATION_DIM + SLOTS + FACES + YAW_SIZE
    raw = torch.as_tensor(real)[None]
    told = torch.tensor([[2, 1]])
    context = policy.prepare(real, (2, 1))
    assert torch.allclose(context[:, -YAW_SIZE:], yaw_feature(raw, told))
    swapped = yaw_feature(target_first(raw, told[:, 0]), told)
    assert not torch.allclose(context[:, -YAW_SIZE:], swapped, atol=1e-3)
    assert torch.allclose(policy.raw_observation(context), raw, atol=1e-5)
    path = tmp_path / "yaw.pt"
    save_policy(policy, path, {})
    again = load_policy(path)
    assert again.yaw_target and not again.knows_front  # no reaches from the front in the data
    assert torch.equal(again.prepare(real, (2, 1)), context)
    assert torch.equal(again.with_mode(again.prepare(real), (2, 1)), context)


CHECKPOINTS = Path(__file__).resolve().parents[2] / "studio" / "policies" / "checkpoints"


def grasp_yaw_error(
    policy: BasePolicy, scene_name: str, seed: int, face: int
) -> tuple[bool, float]:
    """(success, degrees) of one unguided episode told (0, face): how far the hand's yaw is
    from the nearest of the cube's faces when the grasp frame first comes below 7.5 cm."""
    scene = load_named(scene_name, seed)
    planner = BasePlanner(policy)
    planner.modes.mode = (0, face)
    errors: list[float] = []
    cube_yaw = scene.object(scene.task.target).yaw

    def watch(report: StepReport) -> None:
        if not errors and report.ee_pos[2] < 0.075:
            w, x, y, z = report.ee_quat_wxyz
            matrix = torch.as_tensor(Rotation.from_quat([x, y, z, w]).as_matrix())[None]
            yaw = float(hand_yaw(matrix)[0])
            off = abs(math.remainder(yaw - cube_yaw, math.pi / 2))
            errors.append(math.degrees(off))

    result = run_episode(scene, seed, policy, planner=planner, on_action=watch)
    return result.success, errors[0] if errors else 90.0


YAW_SEEDS = range(100, 120)  # the first 20 of the face probe's seeds in docs/results/yaw.json


@pytest.mark.slow
def test_shipped_yaw_policy_turns_the_hand_onto_the_cube_faces_the_face_only_policy_misses() -> (
    None
):
    """single_pick seeds 100-119, told face +90° (the face the face-only policy misses by most):
    the yaw checkpoint (modes_yaw.pt) lifts the cube in at least 17 of the 20 episodes and comes
    down within 10° of a cube face in at least 15, and the face-only target-first checkpoint
    (modes_mlp.pt) in at least 5 fewer. The face probe on seeds 100-149 (docs/results/yaw.json,
    face 2) measured the yaw checkpoint lifting 50 of 50 (p90 error 6.3°) and the face-only one's
    errors at p25 10.1°, median 22.5°: at rates 0.98 lifted and 0.95 within 10°, 16 or fewer
    lifted has probability 0.06% and 14 or fewer within 10° 0.03% (binomial); at 0.25 within
    10°, the face-only one reaches 11 of 20 with probability 0.4%."""
    plain = load_policy(CHECKPOINTS / "modes_mlp.pt")
    policy = load_policy(CHECKPOINTS / "modes_yaw.pt")
    assert policy.yaw_target and not policy.knows_front
    told = [grasp_yaw_error(policy, "single_pick", seed, 2) for seed in YAW_SEEDS]
    face_only = [grasp_yaw_error(plain, "single_pick", seed, 2) for seed in YAW_SEEDS]
    lifted = sum(ok for ok, _ in told)
    within = sum(error < 10.0 for _, error in told)
    plain_within = sum(error < 10.0 for _, error in face_only)
    assert lifted >= 17 and within >= 15, (told, face_only)
    assert plain_within <= within - 5, (told, face_only)
