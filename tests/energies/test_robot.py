"""Panda kinematics, limits and collision spheres against PyBullet, pytorch-kinematics and the URDF.

PyBullet and pytorch-kinematics are independent references here: the library evaluates the tree
itself (energies/kinematics.py) and only reads the URDF's frames through pytorch-kinematics.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import math
import xml.etree.ElementTree as ET
from importlib import resources
from pathlib import Path

import numpy as np
import pybullet as p
import pybullet_data
import pytest
import torch
from scipy.spatial.transform import Rotation

from energies.robot import FINGER_TRAVEL, Panda, urdf_text

POS_TOL = 1e-4  # metres
ROT_TOL = 1e-4  # radians
ARM_BULLET_JOINTS = tuple(range(7))
FINGER_BULLET_JOINTS = (9, 10)
PYBULLET_URDF = Path(pybullet_data.getDataPath()) / "franka_panda" / "panda.urdf"
SHIPPED_DATA = resources.files("energies").joinpath("data")


@pytest.fixture(scope="module")
def panda64() -> Panda:
    return Panda(dtype=torch.float64)


@pytest.fixture(scope="module")
def bullet():
    """A fixed-base Panda in a private DIRECT client: (client, body)."""
    client = p.connect(p.DIRECT)
    body = p.loadURDF(str(PYBULLET_URDF), useFixedBase=True, physicsClientId=client)
    yield client, body
    p.disconnect(client)


def random_configurations(panda: Panda, count: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(count, 7) arm configurations inside the datasheet limits and (count,) finger openings."""
    rng = np.random.default_rng(seed)
    lower, upper = panda.lower.numpy(), panda.upper.numpy()
    q = rng.uniform(lower, upper, size=(count, 7))
    finger = rng.uniform(*FINGER_TRAVEL, size=count)
    return q, finger


def rotation_angle(r_a: np.ndarray, r_b: np.ndarray) -> float:
    """Angle (rad) of the relative rotation r_a^T r_b (atan2 form: accurate near zero)."""
    relative = r_a.T @ r_b
    skew = relative - relative.T
    sin = 0.5 * np.linalg.norm([skew[2, 1], skew[0, 2], skew[1, 0]])
    cos = 0.5 * (np.trace(relative) - 1.0)
    return float(np.arctan2(sin, cos))


def bullet_base_frame(client: int, body: int) -> tuple[np.ndarray, np.ndarray]:
    """World pose (R, p) of the base's URDF link frame (PyBullet reports the base's CoM)."""
    com_pos, com_xyzw = p.getBasePositionAndOrientation(body, physicsClientId=client)
    local_pos, local_xyzw = p.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
    inv_pos, inv_xyzw = p.invertTransform(local_pos, local_xyzw)
    pos, xyzw = p.multiplyTransforms(com_pos, com_xyzw, inv_pos, inv_xyzw)
    return Rotation.from_quat(xyzw).as_matrix(), np.asarray(pos)


def place_bullet_base(client: int, body: int, rot: Rotation, pos: np.ndarray) -> None:
    """Puts the base's URDF link frame at (rot, pos); PyBullet places the base's CoM."""
    local_pos, local_xyzw = p.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
    com_pos, com_xyzw = p.multiplyTransforms(
        np.asarray(pos, dtype=float).tolist(), rot.as_quat().tolist(), local_pos, local_xyzw
    )
    p.resetBasePositionAndOrientation(body, com_pos, com_xyzw, physicsClientId=client)


def place_bullet_base_at_origin(client: int, body: int) -> None:
    place_bullet_base(client, body, Rotation.identity(), np.zeros(3))


def bullet_frames(
    client: int, body: int, q: np.ndarray, finger: float
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every URDF link frame as (R, p) in the world, by link name, at (q, finger)."""
    for joint, value in zip(ARM_BULLET_JOINTS, q, strict=True):
        p.resetJointState(body, joint, float(value), physicsClientId=client)
    for joint in FINGER_BULLET_JOINTS:
        p.resetJointState(body, joint, float(finger), physicsClientId=client)
    frames = {"panda_link0": bullet_base_frame(client, body)}
    for link in range(p.getNumJoints(body, physicsClientId=client)):
        name = p.getJointInfo(body, link, physicsClientId=client)[12].decode()
        state = p.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=client)
        xyzw = state[5]  # PyBullet quaternions are xyzw, as scipy's
        frames[name] = (Rotation.from_quat(xyzw).as_matrix(), np.asarray(state[4]))
    return frames


def assert_frames_match(panda: Panda, q: np.ndarray, finger: np.ndarray, client: int, body: int):
    state = panda.forward(torch.from_numpy(q), torch.from_numpy(finger))
    for n in range(q.shape[0]):
        reference = bullet_frames(client, body, q[n], finger[n])
        assert set(reference) == set(panda.frame_names)
        for f, name in enumerate(panda.frame_names):
            r_ref, p_ref = reference[name]
            r_ours = state.frame_rot[n, f].numpy()
            p_ours = state.frame_pos[n, f].numpy()
            assert np.abs(p_ours - p_ref).max() < POS_TOL, (n, name, p_ours, p_ref)
            assert rotation_angle(r_ours, r_ref) < ROT_TOL, (n, name)
        ee_ref_rot, ee_ref_pos = reference["panda_grasptarget"]
        assert np.abs(state.ee_pos[n].numpy() - ee_ref_pos).max() < POS_TOL
        assert rotation_angle(state.ee_rot[n].numpy(), ee_ref_rot) < ROT_TOL


def test_forward_kinematics_matches_pybullet(panda64: Panda, bullet) -> None:
    """Every link frame and the grasp target agree with PyBullet at random configurations."""
    client, body = bullet
    place_bullet_base_at_origin(client, body)
    q, finger = random_configurations(panda64, 25, seed=0)
    assert panda64.frame_names[panda64.ee_index] == "panda_grasptarget"
    assert_frames_match(panda64, q, finger, client, body)


def test_forward_kinematics_with_moved_base_matches_pybullet(bullet) -> None:
    """A non-identity T_world_base (shifted and rotated) agrees with PyBullet's moved base."""
    client, body = bullet
    base_rot = Rotation.from_rotvec([0.3, -0.5, 1.2])
    base_pos = np.array([0.4, -0.7, 0.25])
    T_world_base = np.eye(4)
    T_world_base[:3, :3] = base_rot.as_matrix()
    T_world_base[:3, 3] = base_pos
    panda = Panda(dtype=torch.float64, T_world_base=torch.from_numpy(T_world_base))
    place_bullet_base(client, body, base_rot, base_pos)
    try:
        base_ref_rot, base_ref_pos = bullet_base_frame(client, body)
        np.testing.assert_allclose(base_ref_pos, base_pos, atol=1e-9)
        assert rotation_angle(base_ref_rot, base_rot.as_matrix()) < 1e-7
        q, finger = random_configurations(panda, 10, seed=1)
        assert_frames_match(panda, q, finger, client, body)
    finally:
        place_bullet_base_at_origin(client, body)


def test_forward_kinematics_matches_pytorch_kinematics(panda64: Panda) -> None:
    """All frames agree with pytorch-kinematics' own forward_kinematics of the same URDF."""
    import pytorch_kinematics as pk

    with contextlib.redirect_stderr(io.StringIO()):
        chain = pk.build_chain_from_urdf(urdf_text().encode()).to(dtype=torch.float64)
    assert chain.get_joint_parameter_names() == [
        *(f"panda_joint{i}" for i in range(1, 8)),
        "panda_finger_joint1",
        "panda_finger_joint2",
    ]
    q, finger = random_configurations(panda64, 32, seed=2)
    q_t, finger_t = torch.from_numpy(q), torch.from_numpy(finger)
    reference = chain.forward_kinematics(torch.cat([q_t, finger_t[:, None], finger_t[:, None]], 1))
    state = panda64.forward(q_t, finger_t)
    assert set(reference) == set(panda64.frame_names)
    for f, name in enumerate(panda64.frame_names):
        matrix = reference[name].get_matrix()
        torch.testing.assert_close(state.frame_rot[:, f], matrix[:, :3, :3], atol=1e-12, rtol=0)
        torch.testing.assert_close(state.frame_pos[:, f], matrix[:, :3, 3], atol=1e-12, rtol=0)


def urdf_forward_kinematics(
    urdf: str, joint_values: dict[str, float]
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Independent float64 FK straight from the URDF XML: link name -> (R, p) in the base frame."""
    joints = ET.fromstring(urdf).findall("joint")
    by_child = {j.find("child").attrib["link"]: j for j in joints}  # type: ignore[union-attr]
    frames: dict[str, tuple[np.ndarray, np.ndarray]] = {}

    def pose(link: str) -> tuple[np.ndarray, np.ndarray]:
        if link in frames:
            return frames[link]
        joint = by_child.get(link)
        if joint is None:  # the root
            frames[link] = (np.eye(3), np.zeros(3))
            return frames[link]
        parent_rot, parent_pos = pose(joint.find("parent").attrib["link"])  # type: ignore[union-attr]
        origin = joint.find("origin")
        xyz = np.array([float(v) for v in origin.attrib.get("xyz", "0 0 0").split()])  # type: ignore[union-attr]
        rpy = [float(v) for v in origin.attrib.get("rpy", "0 0 0").split()]  # type: ignore[union-attr]
        rot = parent_rot @ Rotation.from_euler("xyz", rpy).as_matrix()  # Rz(y) Ry(p) Rx(r)
        pos = parent_pos + parent_rot @ xyz
        kind = joint.attrib["type"]
        if kind in ("revolute", "prismatic"):
            axis_el = joint.find("axis")
            axis = np.array([float(v) for v in axis_el.attrib["xyz"].split()])  # type: ignore[union-attr]
            value = joint_values[joint.attrib["name"]]
            if kind == "revolute":
                rot = rot @ Rotation.from_rotvec(axis / np.linalg.norm(axis) * value).as_matrix()
            else:
                pos = pos + rot @ axis * value
        frames[link] = (rot, pos)
        return frames[link]

    for joint in joints:
        pose(joint.find("child").attrib["link"])  # type: ignore[union-attr]
    return frames


def test_forward_kinematics_matches_independent_urdf_evaluation(panda64: Panda) -> None:
    """A float64 Panda agrees with a float64 FK written here from the URDF XML (rpy, axes, types).

    pytorch-kinematics parses the origins in float32 (documented in energies/kinematics.py), so
    the agreement is to ~1e-7, not to float64 precision: measured 2e-8 m, 9e-8 in rotation entries
    and |R^T R - I| = 3e-8 on the hand frames.
    """
    tolerance = 1e-7
    q, finger = random_configurations(panda64, 4, seed=9)
    state = panda64.forward(torch.from_numpy(q), torch.from_numpy(finger))
    eye = np.eye(3)
    worst_ortho, worst_pos, worst_rot = 0.0, 0.0, 0.0
    for n in range(q.shape[0]):
        values = {f"panda_joint{i + 1}": q[n, i] for i in range(7)}
        values.update(panda_finger_joint1=finger[n], panda_finger_joint2=finger[n])
        reference = urdf_forward_kinematics(urdf_text(), values)
        for f, name in enumerate(panda64.frame_names):
            r_ours = state.frame_rot[n, f].numpy()
            worst_ortho = max(worst_ortho, float(np.abs(r_ours.T @ r_ours - eye).max()))
            worst_pos = max(
                worst_pos, float(np.abs(state.frame_pos[n, f].numpy() - reference[name][1]).max())
            )
            worst_rot = max(worst_rot, float(np.abs(r_ours - reference[name][0]).max()))
    assert worst_pos < tolerance, f"frame origins off by {worst_pos:.3g} m"
    assert worst_rot < tolerance, f"frame rotations off by {worst_rot:.3g}"
    assert worst_ortho < tolerance, f"rotations not orthonormal: |R^T R - I| = {worst_ortho:.3g}"


def test_forward_is_differentiable_gradcheck(panda64: Panda) -> None:
    """Float64 gradcheck of every output with respect to arm joints and finger opening."""
    q, finger = random_configurations(panda64, 2, seed=3)
    finger = np.clip(finger, 0.005, 0.035)  # keep off the clamp at the travel limits
    q_t = torch.from_numpy(q).requires_grad_(True)
    finger_t = torch.from_numpy(finger).requires_grad_(True)

    def outputs(q: torch.Tensor, finger: torch.Tensor):
        s = panda64.forward(q, finger)
        return s.frame_rot, s.frame_pos, s.sphere_centres, s.ee_pos, s.ee_rot

    assert torch.autograd.gradcheck(outputs, (q_t, finger_t), eps=1e-6, atol=1e-7)


def test_forward_with_moved_base_gradcheck() -> None:
    """The analytic backward also holds with a rotated, shifted base."""
    T = torch.eye(4, dtype=torch.float64)
    T[:3, :3] = torch.from_numpy(Rotation.from_rotvec([0.2, 0.9, -0.4]).as_matrix())
    T[:3, 3] = torch.tensor([1.0, -2.0, 0.5])
    panda = Panda(dtype=torch.float64, T_world_base=T)
    q, finger = random_configurations(panda, 2, seed=4)
    q_t = torch.from_numpy(q).requires_grad_(True)
    finger_t = torch.from_numpy(np.clip(finger, 0.005, 0.035)).requires_grad_(True)

    def outputs(q: torch.Tensor, finger: torch.Tensor):
        s = panda.forward(q, finger)
        return s.frame_rot, s.frame_pos, s.sphere_centres

    assert torch.autograd.gradcheck(outputs, (q_t, finger_t), eps=1e-6, atol=1e-7)


def shipped_sphere_table() -> dict[str, list[list[float]]]:
    return json.loads(SHIPPED_DATA.joinpath("panda_collision_spheres.json").read_text())["spheres"]


def test_collision_spheres_ride_on_pybullet_link_frames(panda64: Panda, bullet) -> None:
    """The 61 sphere centres are PyBullet's link frame times the local centres from the JSON."""
    client, body = bullet
    place_bullet_base_at_origin(client, body)
    table = shipped_sphere_table()
    links = [link for link, rows in table.items() for _ in rows]
    local = np.array([row[:3] for rows in table.values() for row in rows])
    radii = np.array([row[3] for rows in table.values() for row in rows])
    assert len(links) == 61 and panda64.num_spheres == 61
    assert list(panda64.sphere_links) == links
    np.testing.assert_array_equal(panda64.sphere_radii.numpy(), radii)
    q, finger = random_configurations(panda64, 8, seed=5)
    state = panda64.forward(torch.from_numpy(q), torch.from_numpy(finger))
    for n in range(q.shape[0]):
        frames = bullet_frames(client, body, q[n], finger[n])
        expected = np.stack(
            [frames[link][0] @ c + frames[link][1] for link, c in zip(links, local, strict=True)]
        )
        assert np.abs(state.sphere_centres[n].numpy() - expected).max() < POS_TOL


# cuRobo's published Franka spheres (configs/robot/spheres/franka_mesh.yml): spheres per link, and
# the SHA-256 of the 61 [x, y, z, radius] rows as sorted compact JSON, taken from the figures when
# they were copied in; an edited figure, a dropped or an added sphere changes one of them.
PUBLISHED_SPHERES_PER_LINK = {
    "panda_link0": 2,
    "panda_link1": 4,
    "panda_link2": 4,
    "panda_link3": 4,
    "panda_link4": 4,
    "panda_link5": 13,
    "panda_link6": 3,
    "panda_link7": 5,
    "panda_hand": 18,
    "panda_leftfinger": 2,
    "panda_rightfinger": 2,
}
PUBLISHED_SPHERES_SHA256 = "7fc89db4c7298f5ca23da7e2aae329430c80f844cb9577c6ee85cb8467b4978f"


def test_sphere_data_is_the_published_table() -> None:
    """The package's sphere figures are the published table's, link by link."""
    table = shipped_sphere_table()
    assert {link: len(rows) for link, rows in table.items()} == PUBLISHED_SPHERES_PER_LINK
    assert table["panda_link0"] == [[0, 0, 0.085, 0.03], [-0.1, 0, 0.085, 0.03]]
    assert table["panda_leftfinger"] == [[0, 0.01, 0.043, 0.011], [0, 0.02, 0.015, 0.011]]
    canonical = json.dumps(table, sort_keys=True, separators=(",", ":")).encode()
    assert hashlib.sha256(canonical).hexdigest() == PUBLISHED_SPHERES_SHA256


def test_shipped_urdf_is_pybullet_data_copy() -> None:
    """energies/data/panda.urdf is byte-identical to pybullet_data's franka_panda/panda.urdf."""
    shipped = SHIPPED_DATA.joinpath("panda.urdf").read_bytes()
    assert shipped == PYBULLET_URDF.read_bytes()
    assert urdf_text().encode() == shipped


def parse_arm_limits(urdf: str) -> dict[str, dict[str, float]]:
    """Per arm joint: soft (safety_controller) and hard (<limit>) bounds, read with ElementTree."""
    result = {}
    for joint in ET.fromstring(urdf).findall("joint"):
        name = joint.attrib["name"]
        if name not in {f"panda_joint{i}" for i in range(1, 8)}:
            continue
        safety = joint.find("safety_controller")
        limit = joint.find("limit")
        assert safety is not None and limit is not None
        result[name] = {
            "soft_lower": float(safety.attrib["soft_lower_limit"]),
            "soft_upper": float(safety.attrib["soft_upper_limit"]),
            "hard_lower": float(limit.attrib["lower"]),
            "hard_upper": float(limit.attrib["upper"]),
        }
    return result


def test_joint_limits_match_urdf(panda64: Panda, bullet) -> None:
    """lower/upper are the safety_controller limits, hard_* the <limit> values (and PyBullet's)."""
    limits = parse_arm_limits(PYBULLET_URDF.read_text())
    names = [f"panda_joint{i}" for i in range(1, 8)]
    assert sorted(limits) == names
    column = {key: [limits[n][key] for n in names] for key in limits[names[0]]}
    assert panda64.lower.tolist() == column["soft_lower"]
    assert panda64.upper.tolist() == column["soft_upper"]
    assert panda64.hard_lower.tolist() == column["hard_lower"]
    assert panda64.hard_upper.tolist() == column["hard_upper"]
    client, body = bullet
    for j in ARM_BULLET_JOINTS:
        info = p.getJointInfo(body, j, physicsClientId=client)
        assert info[1].decode() == names[j]
        assert (info[8], info[9]) == (column["hard_lower"][j], column["hard_upper"][j])
    # The datasheet's range lies strictly inside the hard one, and the datasheet values are known.
    assert bool(torch.all(panda64.hard_lower < panda64.lower))
    assert bool(torch.all(panda64.upper < panda64.hard_upper))
    assert panda64.upper[5].item() == pytest.approx(3.7525)
    assert panda64.lower[3].item() == pytest.approx(-3.0718)


def test_float32_and_float64_agree(panda64: Panda) -> None:
    """The float32 model gives the float64 values to ~1e-5 m; outputs keep their dtype."""
    panda32 = Panda(dtype=torch.float32)
    q, finger = random_configurations(panda64, 16, seed=6)
    s64 = panda64.forward(torch.from_numpy(q), torch.from_numpy(finger))
    s32 = panda32.forward(torch.from_numpy(q).float(), torch.from_numpy(finger).float())
    for name in ("frame_rot", "frame_pos", "sphere_centres", "ee_pos", "ee_rot"):
        a, b = getattr(s32, name), getattr(s64, name)
        assert a.dtype == torch.float32 and b.dtype == torch.float64
        assert (a.double() - b).abs().max().item() < 1e-5, name
    assert panda32.sphere_radii.dtype == torch.float32


def test_batch_dimensions_are_preserved(panda64: Panda) -> None:
    """q (2, 3, 7) gives the same values as the flat (6, 7) batch, reshaped to (2, 3, ...)."""
    q, finger = random_configurations(panda64, 6, seed=7)
    flat = panda64.forward(torch.from_numpy(q), torch.from_numpy(finger))
    nested = panda64.forward(torch.from_numpy(q).view(2, 3, 7), torch.from_numpy(finger).view(2, 3))
    frames = len(panda64.frame_names)
    assert nested.frame_rot.shape == (2, 3, frames, 3, 3)
    assert nested.sphere_centres.shape == (2, 3, 61, 3)
    assert nested.ee_pos.shape == (2, 3, 3) and nested.ee_rot.shape == (2, 3, 3, 3)
    for name in ("frame_rot", "frame_pos", "sphere_centres", "ee_pos", "ee_rot"):
        a, b = getattr(nested, name), getattr(flat, name)
        torch.testing.assert_close(a.reshape(b.shape), b, atol=0, rtol=0)
    # One configuration without a batch dimension.
    single = panda64.forward(torch.from_numpy(q[0]), torch.tensor(finger[0]))
    assert single.ee_pos.shape == (3,)
    torch.testing.assert_close(single.ee_pos, flat.ee_pos[0], atol=0, rtol=0)


def test_default_finger_is_fully_open(panda64: Panda) -> None:
    """finger=None equals an explicit opening of 0.04 m per finger (fingers 8 cm apart)."""
    q, _ = random_configurations(panda64, 3, seed=8)
    q_t = torch.from_numpy(q)
    default = panda64.forward(q_t)
    explicit = panda64.forward(q_t, torch.full((3,), 0.04, dtype=torch.float64))
    torch.testing.assert_close(default.sphere_centres, explicit.sphere_centres, atol=0, rtol=0)
    left = panda64.frame_names.index("panda_leftfinger")
    right = panda64.frame_names.index("panda_rightfinger")
    gap = (default.frame_pos[:, left] - default.frame_pos[:, right]).norm(dim=-1)
    torch.testing.assert_close(gap, torch.full((3,), 0.08, dtype=torch.float64))


def test_ready_pose_points_the_gripper_down(panda64: Panda) -> None:
    """At READY_Q the approach axis (third column of ee_rot) is close to world −z."""
    from energies.robot import READY_Q

    state = panda64.forward(torch.tensor(READY_Q, dtype=torch.float64))
    approach = state.ee_rot[:, 2]
    angle = math.degrees(math.acos(min(1.0, -approach[2].item())))
    assert angle < 1.0
    assert 0.2 < state.ee_pos[0].item() < 0.7 and state.ee_pos[2].item() > 0.1


def test_bad_joint_shape_raises(panda64: Panda) -> None:
    """q whose last dimension is not 7 is refused with a message naming the shape."""
    with pytest.raises(ValueError, match=r"7 arm joints.*\(4, 6\)"):
        panda64.forward(torch.zeros(4, 6, dtype=torch.float64))
