"""Damped-least-squares IK against PyBullet's forward kinematics and scipy's rotations.

Targets are the grasp-frame poses of random configurations inside the datasheet limits, so every
one is reachable; solutions are checked with PyBullet's own kinematics (link 11, the grasp
target), not with the library's errors alone.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pybullet as pb
import pybullet_data
import pytest
import torch
from scipy.spatial.transform import Rotation

from energies.ik import inverse_kinematics, rotation_error
from energies.robot import Panda

POS_TOL = 1e-4  # metres
ROT_TOL = 1e-3  # radians
SEED_NOISE = 0.2  # radians: how far from the answer each solve starts
# Near-singular poses (smallest singular value of the weighted Jacobian ~ 1e-3) shrink their error
# by λ²/(σ² + λ²) per step: about 6 % of random poses need more than the default 100 iterations.
ITERATIONS = 500
GRASP_LINK = 11
PANDA_URDF = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    """Tiny batched solves run about ten times faster on one thread than on contended several."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def panda() -> Panda:
    return Panda(dtype=torch.float64)


@pytest.fixture(scope="module")
def bullet() -> Iterator[tuple[int, int]]:
    """A fixed-base Panda in a private DIRECT client: (client, body)."""
    client = pb.connect(pb.DIRECT)
    body = pb.loadURDF(str(PANDA_URDF), useFixedBase=True, physicsClientId=client)
    yield client, body
    pb.disconnect(client)


def bullet_grasp_pose(bullet: tuple[int, int], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """PyBullet's grasp-target position (3,) and rotation matrix (3, 3) at arm joints q (7,)."""
    client, body = bullet
    for joint, value in enumerate(q):
        pb.resetJointState(body, joint, float(value), physicsClientId=client)
    state = pb.getLinkState(body, GRASP_LINK, computeForwardKinematics=True, physicsClientId=client)
    return np.array(state[4]), Rotation.from_quat(state[5]).as_matrix()


def rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    return float(Rotation.from_matrix(r_a @ r_b.T).magnitude())


def reachable_targets(panda: Panda, count: int, seed: int):
    """(q_true (N, 7), position (N, 3), rotation (N, 3, 3), seed q (N, 7)) inside the limits."""
    rng = np.random.default_rng(seed)
    lower, upper = panda.lower.numpy(), panda.upper.numpy()
    q_true = rng.uniform(lower, upper, size=(count, 7))
    start = np.clip(q_true + rng.uniform(-SEED_NOISE, SEED_NOISE, q_true.shape), lower, upper)
    state = panda.forward(torch.as_tensor(q_true))
    return q_true, state.ee_pos, state.ee_rot, torch.as_tensor(start)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_full_pose_ik_reaches_random_reachable_poses(
    panda: Panda, bullet: tuple[int, int], seed: int
) -> None:
    """Seeded 0.2 rad from a random configuration, IK reaches its pose to 0.1 mm and 1 mrad as
    PyBullet measures it, and reports those same errors itself."""
    _, position, rotation, start = reachable_targets(panda, 48, seed)
    result = inverse_kinematics(panda, position, rotation, start, iterations=ITERATIONS)
    for i, q in enumerate(result.q.numpy()):
        p, r = bullet_grasp_pose(bullet, q)
        position_error = np.linalg.norm(p - position[i].numpy())
        rotation_err = rotation_angle(rotation[i].numpy(), r)
        assert position_error < POS_TOL, (i, position_error)
        assert rotation_err < ROT_TOL, (i, rotation_err)
        assert result.position_error[i].item() == pytest.approx(position_error, abs=1e-6)
        assert result.rotation_error[i].item() == pytest.approx(rotation_err, abs=1e-6)


def test_position_only_ik_reaches_the_point_and_reports_no_rotation_error(
    panda: Panda, bullet: tuple[int, int]
) -> None:
    _, position, _, start = reachable_targets(panda, 48, seed=3)
    result = inverse_kinematics(panda, position, None, start)
    assert torch.equal(result.rotation_error, torch.zeros(48, dtype=torch.float64))
    for i, q in enumerate(result.q.numpy()):
        p, _ = bullet_grasp_pose(bullet, q)
        assert np.linalg.norm(p - position[i].numpy()) < POS_TOL, i


def test_ik_started_at_the_answer_stays_there(panda: Panda) -> None:
    """Zero error is a fixed point: the solver stops at once and returns the seed."""
    q_true, position, rotation, _ = reachable_targets(panda, 8, seed=4)
    result = inverse_kinematics(panda, position, rotation, torch.as_tensor(q_true))
    np.testing.assert_allclose(result.q.numpy(), q_true, atol=1e-12)
    assert float(result.position_error.max()) < 1e-12


def test_results_respect_the_robots_limits(panda: Panda) -> None:
    """Seeds beyond the limits and targets out of reach (2 m away) still give q in [lower,
    upper], also for limits narrowed as the demonstrator narrows them."""
    rng = np.random.default_rng(5)
    hard_lo, hard_hi = panda.hard_lower.numpy(), panda.hard_upper.numpy()
    start = torch.as_tensor(rng.uniform(hard_lo - 0.5, hard_hi + 0.5, size=(32, 7)))
    far = torch.as_tensor(rng.normal(size=(32, 3)))
    far = 2.0 * far / far.norm(dim=-1, keepdim=True)
    rotation = torch.as_tensor(Rotation.random(32, random_state=5).as_matrix())
    for margin in (0.0, 0.3):
        robot = Panda(dtype=torch.float64)
        robot.lower, robot.upper = robot.lower + margin, robot.upper - margin
        for target_rotation in (rotation, None):
            q = inverse_kinematics(robot, far, target_rotation, start, iterations=40).q
            assert bool((q >= robot.lower).all() and (q <= robot.upper).all())
            assert bool(((q == robot.lower) | (q == robot.upper)).any())  # it pushed at them
        # A reachable target whose answer lies inside the narrowed box is still reached.
        q_true, position, target_rot, seed_q = reachable_targets(robot, 16, seed=6)
        result = inverse_kinematics(robot, position, target_rot, seed_q, iterations=ITERATIONS)
        assert bool((result.q >= robot.lower).all() and (result.q <= robot.upper).all())


@pytest.mark.parametrize("seed", [0, 1])
def test_rotation_error_is_scipys_rotation_vector_of_target_times_current_transposed(
    seed: int,
) -> None:
    current = Rotation.random(256, random_state=seed).as_matrix()
    target = Rotation.random(256, random_state=seed + 100).as_matrix()
    ours = rotation_error(torch.as_tensor(current), torch.as_tensor(target)).numpy()
    expected = Rotation.from_matrix(target @ np.swapaxes(current, -1, -2)).as_rotvec()
    np.testing.assert_allclose(np.linalg.norm(ours, axis=-1), np.linalg.norm(expected, axis=-1))
    np.testing.assert_allclose(ours, expected, atol=1e-9)


@pytest.mark.parametrize("angle", [0.0, 1e-9, 1e-4, 0.5, 2.0, 3.0, math.pi - 1e-3])
def test_rotation_error_recovers_a_known_turn_about_a_known_axis(angle: float) -> None:
    axis = np.array([0.3, -0.4, 0.5]) / np.linalg.norm([0.3, -0.4, 0.5])
    current = Rotation.from_euler("xyz", [0.2, -0.7, 1.1]).as_matrix()
    target = Rotation.from_rotvec(angle * axis).as_matrix() @ current
    ours = rotation_error(torch.as_tensor(current)[None], torch.as_tensor(target)[None])[0]
    np.testing.assert_allclose(ours.numpy(), angle * axis, atol=1e-9)


@pytest.mark.parametrize("short", [0.0, 1e-8, 1e-7])
def test_rotation_error_of_a_half_turn_is_pi(short: float) -> None:
    """A turn of π − short about z: the error's magnitude is that angle (scipy agrees)."""
    target = Rotation.from_rotvec([0.0, 0.0, math.pi - short]).as_matrix()
    ours = rotation_error(torch.eye(3, dtype=torch.float64)[None], torch.as_tensor(target)[None])
    expected = Rotation.from_matrix(target).magnitude()
    assert expected == pytest.approx(math.pi - short, abs=1e-12)
    assert float(ours.norm()) == pytest.approx(expected, abs=1e-6)


def test_ik_turns_the_hand_a_half_turn_about_its_axis(
    panda: Panda, bullet: tuple[int, int]
) -> None:
    """Target: the seed's own pose turned π about the grasp z axis (joint 7 can make it, from
    −1.5 rad to about 1.64 rad). The position is already right; the orientation is not."""
    q_seed = np.array([0.1, 0.2, -0.1, -2.0, 0.1, 2.0, -1.5])
    state = panda.forward(torch.as_tensor(q_seed)[None])
    half_turn = torch.as_tensor(Rotation.from_euler("z", math.pi).as_matrix())
    target = state.ee_rot @ half_turn
    result = inverse_kinematics(
        panda, state.ee_pos, target, torch.as_tensor(q_seed)[None], iterations=ITERATIONS
    )
    _, r = bullet_grasp_pose(bullet, result.q[0].numpy())
    assert rotation_angle(target[0].numpy(), r) < ROT_TOL
