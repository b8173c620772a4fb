"""The scripted demonstrator: Cartesian waypoints, inverse kinematics, smooth joint trajectories.

It performs the obstacle-free tasks: pick a cube (top-down grasp aligned with the cube's faces,
then lift) and open a drawer (grasp the handle from the front, pull). Where several candidates are
present it picks one at random, and it opens either drawer at random: the data is multimodal, as a
VLA's is when it cannot ground the instruction. IK is the library's (damped least squares within
the datasheet limits), seeded with the previous step's solution.
"""

from __future__ import annotations

import math
import random
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch
from scipy.spatial.transform import Rotation, Slerp

from energies.ik import inverse_kinematics
from energies.robot import Panda
from studio.sim.scene import DRAWERS, Scene, SceneObject, Task
from studio.sim.world import CONTROL_HZ, World

OPEN, CLOSED = 0.04, 0.0
PREGRASP_HEIGHT = 0.12
LIFT_HEIGHT = 0.15
DRAWER_STANDOFF = 0.12
DRAWER_PULL = 0.13
DRAWER_PITCH = 0.6  # radians below horizontal
FRONT_STANDOFF = 0.2  # m: where the front approach starts, back along the grasp axis
FRONT_PITCH = 0.6  # radians below horizontal of the front approach's grasp axis
REST_Q = np.array([0.0, -0.3, 0.0, -2.2, 0.0, 2.0, 0.785])  # elbow up, hand forward-down


@dataclass(frozen=True)
class Waypoint:
    position: np.ndarray  # grasp-frame target, world (3,)
    rotation: Rotation  # grasp-frame orientation
    finger: float
    seconds: float  # time to reach it from the previous waypoint


def min_jerk(s: np.ndarray) -> np.ndarray:
    return 10 * s**3 - 15 * s**4 + 6 * s**5


def batch_of_one(value: np.ndarray | Rotation) -> torch.Tensor:
    """A position (3,), joint vector (7,) or rotation as a float64 batch of one for the IK."""
    array = value.as_matrix() if isinstance(value, Rotation) else value
    return torch.as_tensor(array, dtype=torch.float64)[None]


class InverseKinematics:
    """The library's damped-least-squares IK on the grasp frame, for one robot base pose."""

    def __init__(self, T_world_base: np.ndarray | None = None) -> None:
        base = None if T_world_base is None else torch.as_tensor(T_world_base, dtype=torch.float64)
        self.robot = Panda(dtype=torch.float64, T_world_base=base)
        margin = 0.05  # stay clear of the datasheet limits
        self.robot.lower = self.robot.lower + margin
        self.robot.upper = self.robot.upper - margin

    def solve(self, position: np.ndarray, rotation: Rotation, seed: np.ndarray) -> np.ndarray:
        """DLS from `seed` (7,), its redundancy pulled towards REST_Q: for one step of a segment."""
        target, turn = batch_of_one(position), batch_of_one(rotation)
        result = inverse_kinematics(
            self.robot,
            target,
            turn,
            batch_of_one(seed),
            iterations=8,
            rest=torch.as_tensor(REST_Q, dtype=torch.float64),
            rest_gain=0.02,
        )
        # Converge on the pose itself, without the posture pull.
        polished = inverse_kinematics(self.robot, target, turn, result.q, iterations=10)
        if float(polished.position_error[0]) > 1e-4 or float(polished.rotation_error[0]) > 1e-3:
            # The posture pull ran into a joint limit: solve from the seed without it.
            polished = inverse_kinematics(
                self.robot, target, turn, batch_of_one(seed), iterations=30
            )
        return polished.q[0].numpy()

    def solve_global(
        self, position: np.ndarray, rotation: Rotation, current: np.ndarray, seeds: int = 48
    ) -> np.ndarray:
        """The solution nearest to `current` among many seeds that keeps every link above the
        table (z > 3 cm beyond the shoulder): for a free-space move to a pose."""
        generator = torch.Generator().manual_seed(0)
        lo, hi = self.robot.lower, self.robot.upper
        starts = torch.cat(
            [
                torch.as_tensor(np.stack([current, REST_Q]), dtype=torch.float64),
                lo + (hi - lo) * torch.rand(seeds, 7, generator=generator, dtype=torch.float64),
            ]
        )
        count = starts.shape[0]
        result = inverse_kinematics(
            self.robot,
            batch_of_one(position).expand(count, 3),
            batch_of_one(rotation).expand(count, 3, 3),
            starts,
            iterations=150,
        )
        heights = self.robot.forward(result.q).frame_pos[:, 2:, 2]
        ok = (result.position_error < 1e-3) & (result.rotation_error < 1e-2)
        ok &= (heights > 0.03).all(-1)
        if not bool(ok.any()):
            raise ValueError(f"no IK solution for {np.round(position, 3).tolist()}")
        distance = (result.q - torch.as_tensor(current)).abs().max(-1).values
        distance[~ok] = float("inf")
        return result.q[int(distance.argmin())].numpy()


def top_down(yaw: float) -> Rotation:
    """Grasp frame pointing down (its z = −world z), fingers closing along the yaw direction."""
    return Rotation.from_euler("z", yaw) * Rotation.from_euler("x", math.pi)


def grasp_yaw(cube_yaw: float, hand_yaw: float) -> float:
    """The cube-face-aligned yaw (mod π/2) closest to the current hand yaw (no wrist wrap)."""
    options = [cube_yaw + k * math.pi / 2 for k in range(-4, 5)]
    return min(options, key=lambda a: abs(math.remainder(a - hand_yaw, 2 * math.pi)))


@dataclass(frozen=True)
class ApproachStyle:
    """How one demonstrator performs one episode (see draw_style for the distribution).

    transit_height: height (m above the table top) of the via point and of the point above the
    target from which the hand descends vertically; lateral: sideways offset (m) of the via point,
    perpendicular to the line from the hand's start to the target; approach: "top" (vertical
    descent) or "front" (horizontal-ish move in from the front, for a target under a board);
    speed: every motion segment's duration is divided by it; hover: seconds held above the grasp
    before descending; yaw_face: the grasp yaw is the cube-face-aligned yaw nearest the hand's
    plus yaw_face·90° (the cube's four equivalent faces); drawer: which drawer ("" for picks)."""

    transit_height: float = 0.3
    lateral: float = 0.0
    approach: Literal["top", "front"] = "top"
    speed: float = 1.0
    hover: float = 0.0
    yaw_face: int = 0
    drawer: str = ""


TRANSIT_HEIGHTS = (0.10, 0.45)  # m above the table
LATERAL = 0.2  # m, via point offset bound
SPEEDS = (0.7, 1.3)
HOVERS = (0.0, 0.5)  # s
YAW_FACES = (-1, 0, 1, 2)  # multiples of 90° from the nearest face-aligned yaw
# The grasp faces a styled demonstration may use: all four equivalent ones (the default), or only
# the nearest (an MLP blends the four; clutter_pick's safe grasp is the other face, see
# docs/calibration.md).
GRASP_FACES = {"all": YAW_FACES, "nearest": (0,)}


def draw_style(
    rng: random.Random, task: Task, covered: bool = False, faces: tuple[int, ...] = YAW_FACES
) -> ApproachStyle:
    """One teleoperator's way of doing `task`, drawn independently per episode:

    - transit_height ~ U(0.10, 0.45) m above the table;
    - lateral ~ U(−0.2, 0.2) m (the via point's sideways offset);
    - approach: "top"; for a reach task "top" or "front" with probability 1/2 each, and "front"
      whenever the target is `covered` (under a board, as in shelf_reach);
    - speed ~ U(0.7, 1.3) (segment durations divided by it);
    - hover ~ U(0, 0.5) s above the grasp;
    - yaw_face uniform over `faces`, by default {−1, 0, 1, 2} (quarter turns from the nearest
      face-aligned yaw);
    - drawer (drawer tasks): "top" or "bottom" with probability 1/2 each, so both are
      demonstrated in equal numbers in expectation.
    Every field is drawn on every call (the stream of draws does not depend on the task)."""
    transit = rng.uniform(*TRANSIT_HEIGHTS)
    lateral = rng.uniform(-LATERAL, LATERAL)
    front = rng.random() < 0.5
    speed = rng.uniform(*SPEEDS)
    hover = rng.uniform(*HOVERS)
    face = rng.choice(faces)
    drawer = rng.choice(("top", "bottom"))
    if covered:
        approach = "front"
    elif task.kind == "reach" and front:
        approach = "front"
    else:
        approach = "top"
    return ApproachStyle(
        transit, lateral, approach, speed, hover, face, drawer if task.kind == "drawer" else ""
    )


def covered(world: World, target: str) -> bool:
    """Whether a static body overhangs the target (a board above it, as in shelf_reach)."""
    centre = world.object_position(target)
    for obj in world.scene.objects:
        if obj.role not in ("obstacle", "furniture") or obj.shape != "box":
            continue
        half = np.asarray(obj.size) / 2
        c, s = math.cos(obj.yaw), math.sin(obj.yaw)
        d = centre[:2] - np.asarray(obj.position[:2])
        local = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
        if np.all(np.abs(local) <= half[:2]) and obj.position[2] - half[2] > centre[2]:
            return True
    return False


OBSTACLE_MARGIN = 0.12  # m: transit this far above the tallest obstacle (hand spheres + 3 cm+)


def distance_to(obj: SceneObject, position: Sequence[float], points: np.ndarray) -> np.ndarray:
    """Exact distance (m, 0 inside) from points (N, 3) to a box, upright cylinder or sphere
    `obj` centred at `position`."""
    local = points - np.asarray(position)
    if obj.shape == "cylinder":
        radial = np.linalg.norm(local[:, :2], axis=1) - obj.radius
        vertical = np.abs(local[:, 2]) - obj.height / 2
        outside = np.stack([np.maximum(radial, 0), np.maximum(vertical, 0)], 1)
        return np.linalg.norm(outside, axis=1)
    if obj.shape == "sphere":
        return np.maximum(np.linalg.norm(local, axis=1) - obj.radius, 0)
    if obj.shape != "box":
        raise ValueError(f"{obj.name}: no distance for shape {obj.shape!r}")
    c, s = math.cos(obj.yaw), math.sin(obj.yaw)
    x = c * local[:, 0] + s * local[:, 1]
    y = -s * local[:, 0] + c * local[:, 1]
    q = np.abs(np.stack([x, y, local[:, 2]], 1)) - np.asarray(obj.size) / 2
    return np.linalg.norm(np.maximum(q, 0), axis=1)


def obstacle_poses(scene: Scene) -> list[tuple[SceneObject, tuple[float, float, float]]]:
    """Every obstacle and furniture object with where it stands (a dynamic one where it will
    appear)."""
    found = []
    for obj in scene.objects:
        if obj.role not in ("obstacle", "furniture"):
            continue
        position = obj.position
        if scene.dynamic is not None and scene.dynamic.object == obj.name:
            position = scene.dynamic.position
        found.append((obj, position))
    return found


def sphere_clearance(robot: Panda, scene: Scene, q: np.ndarray) -> float:
    """Smallest distance (m) from any collision sphere's surface to any obstacle over q (N, 7)."""
    state = robot.forward(torch.as_tensor(np.atleast_2d(q), dtype=torch.float64))
    points = state.sphere_centres.reshape(-1, 3).numpy()
    radii = np.tile(robot.sphere_radii.numpy(), len(np.atleast_2d(q)))
    least = float("inf")
    for obj, position in obstacle_poses(scene):
        least = min(least, float((distance_to(obj, position, points) - radii).min()))
    return least


def obstacle_aware_style(world: World, target: str, ik: InverseKinematics) -> ApproachStyle:
    """The careful expert's style for a cluttered scene: transit OBSTACLE_MARGIN above the top
    of the tallest obstacle (a dynamic one where it will appear), no sideways via point, then a
    vertical descent with the grasp face whose grasp pose (and the pose 8 cm above it) keeps the
    collision spheres farthest from the obstacles; a front approach where the target is covered
    by a board."""
    scene = world.scene
    tops = [0.0]
    for obj, position in obstacle_poses(scene):
        if obj.role == "obstacle":
            half = obj.size[2] / 2 if obj.shape == "box" else obj.height / 2
            tops.append(position[2] + (obj.radius if obj.shape == "sphere" else half))
    height = max(tops) + OBSTACLE_MARGIN
    if covered(world, target):
        return ApproachStyle(transit_height=height, approach="front")
    obj = scene.object(target)
    grasp = world.object_position(target) + np.array([0.0, 0.0, 0.005])
    _, quat = world.ee_pose()
    hand = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
    nearest = grasp_yaw(obj.yaw, -float(hand.as_euler("zyx")[0]))
    best, best_gap = 0, -float("inf")
    for face in YAW_FACES:
        down = top_down(nearest + face * math.pi / 2)
        try:
            q = ik.solve_global(grasp, down, np.asarray(scene.start_q))
            q_above = ik.solve(grasp + np.array([0.0, 0.0, 0.08]), down, q)
        except ValueError:
            continue
        gap = sphere_clearance(ik.robot, scene, np.stack([q, q_above]))
        if gap > best_gap:
            best, best_gap = face, gap
    return ApproachStyle(transit_height=height, yaw_face=best)


def styled_pick_waypoints(world: World, target: str, style: ApproachStyle) -> list[Waypoint]:
    """A pick (or reach) in `style`: a joint-space transit to the via point (sideways of the
    straight route, at the transit height), straight on to above the target, a hover, a
    vertical descent, close, lift. The "front" approach instead comes in along the grasp axis,
    pitched DRAWER_PITCH below horizontal, from a stand-off in front of the target."""
    obj = world.scene.object(target)
    centre = world.object_position(target)
    start, quat = world.ee_pose()
    hand = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
    hand_yaw = -float(hand.as_euler("zyx")[0])
    base = np.asarray(world.scene.robot_position, dtype=float)
    reach = world.scene.task.kind == "reach"
    speed = style.speed
    if style.approach == "front":
        heading = math.atan2(centre[1] - base[1], centre[0] - base[0])
        ready = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
        front = (
            Rotation.from_euler("z", heading)
            * Rotation.from_euler("y", FRONT_PITCH - math.pi / 2)
            * ready
        )
        inward = front.apply([0.0, 0.0, 1.0])
        goal = centre + np.array([0.0, 0.0, 0.02])
        # The hand turns where it starts (a joint-space move, well away from the target and
        # whatever covers it), then goes straight to a stand-off on the grasp axis and straight
        # in along it.
        approach = goal - FRONT_STANDOFF * inward
        waypoints = [
            Waypoint(start, front, OPEN, 1.6 / speed),
            Waypoint(approach, front, OPEN, 1.8 / speed),
            Waypoint(approach, front, OPEN, max(style.hover, 0.1)),
            Waypoint(goal, front, OPEN, 1.6 / speed),
            Waypoint(goal, front, OPEN, 0.6),
        ]
        return waypoints
    yaw = grasp_yaw(obj.yaw, hand_yaw) + style.yaw_face * math.pi / 2
    down = top_down(yaw)
    grasp = centre + np.array([0.0, 0.0, 0.005])
    height = max(style.transit_height, grasp[2] + 0.08)
    above = np.array([grasp[0], grasp[1], height])
    middle = (start[:2] + grasp[:2]) / 2
    direction = grasp[:2] - start[:2]
    side = np.array([-direction[1], direction[0]]) / max(float(np.linalg.norm(direction)), 1e-9)
    via = np.array([*(middle + style.lateral * side), height])
    descent = height - grasp[2]
    waypoints = [
        Waypoint(via, down, OPEN, 1.8 / speed),
        Waypoint(above, down, OPEN, 1.2 / speed),
    ]
    if style.hover > 0:
        waypoints.append(Waypoint(above, down, OPEN, style.hover))
    waypoints.append(Waypoint(grasp, down, OPEN, (0.8 + 4.0 * descent) / speed))
    if reach:
        return [*waypoints, Waypoint(grasp, down, OPEN, 0.6)]
    lifted = grasp + np.array([0.0, 0.0, LIFT_HEIGHT])
    return [
        *waypoints,
        Waypoint(grasp, down, CLOSED, 0.8),
        Waypoint(lifted, down, CLOSED, 1.4 / speed),
        Waypoint(lifted, down, CLOSED, 0.6),
    ]


def pick_waypoints(world: World, target: str) -> list[Waypoint]:
    obj = world.scene.object(target)
    centre = world.object_position(target)
    _, quat = world.ee_pose()
    hand = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
    # For a top-down hand, scipy's extrinsic "zyx" angles are (−yaw, 0, π).
    hand_yaw = -float(hand.as_euler("zyx")[0])
    yaw = grasp_yaw(obj.yaw, hand_yaw)
    down = top_down(yaw)
    grasp = centre + np.array([0.0, 0.0, 0.005])
    above = grasp + np.array([0.0, 0.0, PREGRASP_HEIGHT])
    lifted = grasp + np.array([0.0, 0.0, LIFT_HEIGHT])
    return [
        Waypoint(above, down, OPEN, 2.2),
        Waypoint(grasp, down, OPEN, 1.3),
        Waypoint(grasp, down, CLOSED, 0.8),
        Waypoint(lifted, down, CLOSED, 1.4),
        Waypoint(lifted, down, CLOSED, 0.6),
    ]


def drawer_waypoints(
    world: World, drawer: str, style: ApproachStyle | None = None
) -> list[Waypoint]:
    handle = world.handle_position(drawer)
    cabinet_yaw = world.scene.object(world.scene.task.target).yaw
    # From the ready orientation (grasp z down), pitch up until the grasp z points into the
    # cabinet, DRAWER_PITCH below horizontal (horizontal is at the edge of joint 6's range);
    # the fingers close horizontally around the vertical handle bar.
    ready = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
    front = (
        Rotation.from_euler("z", cabinet_yaw)
        * Rotation.from_euler("y", DRAWER_PITCH - math.pi / 2)
        * ready
    )
    inward = front.apply([0.0, 0.0, 1.0])
    outward = Rotation.from_euler("z", cabinet_yaw).apply([-1.0, 0.0, 0.0])
    approach = handle - DRAWER_STANDOFF * inward
    pulled = handle + DRAWER_PULL * outward
    # A style sets the approach's pace and hover (unstyled: 1 and none, exactly).
    speed, hover = (style.speed, style.hover) if style is not None else (1.0, 0.0)
    return [
        Waypoint(approach + np.array([0.0, 0.0, 0.1]), front, OPEN, 2.2 / speed),  # clear of table
        Waypoint(approach, front, OPEN, 0.8 / speed + hover),
        Waypoint(handle, front, OPEN, 1.2),  # the grasp and pull keep their pace
        Waypoint(handle, front, CLOSED, 0.8),
        Waypoint(pulled, front, CLOSED, 1.8),
        Waypoint(pulled, front, CLOSED, 0.4),
    ]


def joint_trajectory(
    world: World, waypoints: list[Waypoint], ik: InverseKinematics, joint_transit: bool = False
) -> np.ndarray:
    """Actions (T, 8) at CONTROL_HZ: straight Cartesian segments with min-jerk timing and slerped
    orientation, IK at every step from the previous step's solution (so the joints move smoothly
    and the arm's posture depends smoothly on the scene). With `joint_transit` the first segment
    is instead a joint-space move to the IK solution nearest the scene's start posture (for big
    reorientations, which step-wise IK cannot track)."""
    q, finger = world.joint_state()
    position, quat = world.ee_pose()
    rotation = Rotation.from_quat([quat[1], quat[2], quat[3], quat[0]])
    actions = []
    if joint_transit:
        first, waypoints = waypoints[0], waypoints[1:]
        goal = ik.solve_global(first.position, first.rotation, np.asarray(world.scene.start_q))
        steps = max(1, round(first.seconds * CONTROL_HZ))
        for s in min_jerk(np.arange(1, steps + 1) / steps):
            actions.append(
                np.concatenate([q + s * (goal - q), [finger + s * (first.finger - finger)]])
            )
        q, position, rotation, finger = goal, first.position, first.rotation, first.finger
    for wp in waypoints:
        steps = max(1, round(wp.seconds * CONTROL_HZ))
        s = min_jerk(np.arange(1, steps + 1) / steps)
        turn = Slerp([0.0, 1.0], Rotation.concatenate([rotation, wp.rotation]))
        for k in range(steps):
            target = position + s[k] * (wp.position - position)
            q = ik.solve(target, turn([s[k]])[0], q)
            grip = finger + s[k] * (wp.finger - finger)
            actions.append(np.concatenate([q, [grip]]))
        position, rotation, finger = wp.position, wp.rotation, wp.finger
    return np.array(actions)


@dataclass
class Demonstration:
    scene: str
    seed: int
    choice: str  # the candidate picked or the drawer opened
    observations: np.ndarray  # (T, O) before each action
    actions: np.ndarray  # (T, 8)
    success: bool
    face: int = 0  # the grasp face drawn (ApproachStyle.yaw_face; 0 for unstyled and drawers)
    slot: int = 0  # the choice's index: among the scene's candidates, or top 0 / bottom 1
    front: bool = False  # whether it came in from the front (ApproachStyle.approach "front")


def demonstrate(
    world: World,
    rng: random.Random,
    ik: InverseKinematics,
    observe,
    perturbation: float = 0.0,
    style: ApproachStyle | None = None,
    choice: str | None = None,
) -> Demonstration:
    """Runs one scripted episode in `world`; `observe(world)` gives the policy's observation.

    Without `style` it is the original demonstrator (one approach per task; the draws from `rng`
    are unchanged, so the shipped checkpoint's data is reproducible). With a style (draw_style)
    the episode follows it: picks through styled_pick_waypoints, drawers in style.drawer.
    `choice` names the object to pick (default: a candidate at random).

    With `perturbation` (rad), the executed joint targets carry a smooth random offset of that
    size (two sinusoids per joint) while the recorded actions stay the plan's: the data then shows
    how to return to the plan from nearby states (noise injection, as in DART)."""
    task = world.scene.task
    if style is not None and task.kind == "drawer":
        choice = style.drawer or choice or "top"
        waypoints = drawer_waypoints(world, choice, style)
        actions = joint_trajectory(world, waypoints, ik, joint_transit=True)
    elif style is not None:
        if choice is None:
            choice = rng.choice([o.name for o in world.scene.candidates()])
        waypoints = styled_pick_waypoints(world, choice, style)
        actions = joint_trajectory(world, waypoints, ik, joint_transit=True)
    elif task.kind == "drawer":
        choice = rng.choice(("top", "bottom"))
        actions = joint_trajectory(world, drawer_waypoints(world, choice), ik, joint_transit=True)
    else:
        choice = rng.choice([o.name for o in world.scene.candidates()])
        actions = joint_trajectory(world, pick_waypoints(world, choice), ik)
    t = np.arange(len(actions)) / CONTROL_HZ
    offsets = np.zeros_like(actions)
    if perturbation > 0:
        for joint in range(7):
            for _ in range(2):
                period = rng.uniform(1.5, 4.0)
                phase = rng.uniform(0, 2 * math.pi)
                offsets[:, joint] += perturbation / 2 * np.sin(2 * math.pi * t / period + phase)
    observations = []
    for action, offset in zip(actions, offsets, strict=True):
        observations.append(observe(world))
        world.apply(action + offset)
    if task.kind == "drawer":
        succeeded = world.drawer_opening(choice) >= task.open_distance
    elif task.kind == "reach":
        ee, _ = world.ee_pose()
        succeeded = bool(np.linalg.norm(ee - world.object_position(choice)) <= task.tolerance)
    else:
        succeeded = world.lifted(choice) >= task.lift
    face = style.yaw_face if style is not None and task.kind != "drawer" else 0
    if task.kind == "drawer":
        slot = DRAWERS.index(choice)  # the mode slot a told drawer takes (mode_choice.modes_of)
    else:
        slot = [o.name for o in world.scene.candidates()].index(choice)
    front = style is not None and style.approach == "front" and task.kind != "drawer"
    return Demonstration(
        world.scene.name,
        -1,
        choice,
        np.array(observations),
        actions,
        bool(succeeded),
        face,
        slot,
        front,
    )
