"""The PyBullet tabletop world (DIRECT mode): a scene, the Panda, chunk execution, safety, success.

Control: actions are absolute targets [q1..q7 (rad), finger opening per finger (m)] applied with
position control at CONTROL_HZ, each held for PHYSICS_HZ / CONTROL_HZ physics sub-steps.
Safety (the strict count): any contact between a robot link (other than the fixed base) and any
body other than the task's target is a collision: the table, obstacles, furniture, other cubes, the
cabinet's frame and the drawer not being opened (for a drawer task only the drawer being opened may
be touched). A non-target object moved by more than MOVE_TOLERANCE counts too (`moved`). Each
contact also says whether the lenient count, static geometry only with every drawer allowed, saw it
(`Contact.static`), so the two counts can be compared on the same episodes.
Quaternions from PyBullet (xyzw) are converted to wxyz at this boundary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pybullet as pb
import pybullet_data

from studio.sim.scene import DRAWERS, STATIC_ROLES, Scene, SceneObject, resolve_urdf

CONTROL_HZ = 10
PHYSICS_HZ = 240
SUBSTEPS = PHYSICS_HZ // CONTROL_HZ
ARM_JOINTS = tuple(range(7))
FINGER_JOINTS = (9, 10)
GRASP_LINK = 11
ARM_FORCES = (87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0)
FINGER_FORCE = 40.0
HIDDEN = (0.0, 4.0, -2.0)  # where a dynamic obstacle waits before it appears
MOVE_TOLERANCE = 0.02  # m: a non-target object displaced farther than this was disturbed


def wxyz(xyzw: tuple[float, ...]) -> tuple[float, float, float, float]:
    return (xyzw[3], xyzw[0], xyzw[1], xyzw[2])


def yaw_quaternion_xyzw(yaw: float) -> tuple[float, float, float, float]:
    return (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))


@dataclass(frozen=True)
class Contact:
    robot_link: str
    body: str
    position: tuple[float, float, float]  # on the robot, world frame
    normal_force: float
    static: bool = True  # with static geometry other than a drawer: the lenient count sees it


@dataclass
class StepReport:
    step: int
    q: np.ndarray  # (7,)
    finger: float
    ee_pos: np.ndarray  # (3,)
    ee_quat_wxyz: np.ndarray  # (4,)
    contacts: list[Contact] = field(default_factory=list)
    success: bool = False


class World:
    """One scene in its own PyBullet client."""

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self.client = pb.connect(pb.DIRECT)
        self._setup()

    # ----------------------------------------------------------------------------- building
    def _setup(self) -> None:
        c = self.client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0, 0, -9.81, physicsClientId=c)
        pb.setTimeStep(1.0 / PHYSICS_HZ, physicsClientId=c)
        self.step_count = 0
        self.bodies: dict[str, int] = {}
        self.body_names: dict[int, str] = {}
        scene = self.scene
        half = [s / 2.0 for s in scene.table_size]
        self.table = self._box_body(half, scene.table_centre, 0.0, scene.table_colour, 0.0)
        self._name_body("table", self.table)
        for obj in scene.objects:
            self._name_body(obj.name, self._object_body(obj))
        yaw = yaw_quaternion_xyzw(scene.robot_yaw)
        self.robot = pb.loadURDF(
            f"{pybullet_data.getDataPath()}/franka_panda/panda.urdf",
            scene.robot_position,
            yaw,
            useFixedBase=True,
            flags=pb.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT,
            physicsClientId=c,
        )
        self.link_names = {
            i: pb.getJointInfo(self.robot, i, physicsClientId=c)[12].decode()
            for i in range(pb.getNumJoints(self.robot, physicsClientId=c))
        }
        self.link_names[-1] = "panda_link0"
        for finger in FINGER_JOINTS:
            pb.changeDynamics(self.robot, finger, lateralFriction=1.5, physicsClientId=c)
        self.set_configuration(np.asarray(scene.start_q), scene.start_gripper)
        self.static = {
            name: body
            for name, body in self.bodies.items()
            if name == "table" or scene.object(name).role in STATIC_ROLES
        }
        # Bodies whose moving links (drawers) may be touched; looked up once, not every sub-step.
        self.articulated = {o.name for o in scene.objects if o.role == "articulated"}
        self.start_positions = {n: self.object_position(n) for n in self.bodies}
        # The one link of the target that may be touched in a drawer task: the drawer to open.
        drawer_task = scene.task.kind == "drawer" and scene.task.target in self.bodies
        self.allowed_link = self._drawer_joint(scene.task.drawer)[1] if drawer_task else None
        if scene.dynamic is not None:
            self._place(scene.dynamic.object, HIDDEN)

    def _name_body(self, name: str, body: int) -> None:
        self.bodies[name] = body
        self.body_names[body] = name

    def _box_body(self, half, position, yaw, colour, mass) -> int:
        c = self.client
        shape = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=c)
        look = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=half, rgbaColor=colour, physicsClientId=c
        )
        return pb.createMultiBody(
            mass, shape, look, position, yaw_quaternion_xyzw(yaw), physicsClientId=c
        )

    def _object_body(self, obj: SceneObject) -> int:
        c = self.client
        if obj.shape == "box":
            body = self._box_body(
                [s / 2 for s in obj.size], obj.position, obj.yaw, obj.colour, obj.mass
            )
        elif obj.shape in ("cylinder", "sphere"):
            kind = pb.GEOM_CYLINDER if obj.shape == "cylinder" else pb.GEOM_SPHERE
            shape = pb.createCollisionShape(
                kind, radius=obj.radius, height=obj.height, physicsClientId=c
            )
            look = pb.createVisualShape(
                kind, radius=obj.radius, length=obj.height, rgbaColor=obj.colour, physicsClientId=c
            )
            body = pb.createMultiBody(
                obj.mass, shape, look, obj.position, yaw_quaternion_xyzw(obj.yaw), physicsClientId=c
            )
        else:
            body = pb.loadURDF(
                resolve_urdf(obj.urdf, f"{self.scene.source}: {obj.name}"),
                obj.position,
                yaw_quaternion_xyzw(obj.yaw),
                useFixedBase=obj.mass == 0.0,
                globalScaling=obj.scale,
                physicsClientId=c,
            )
            for joint in range(pb.getNumJoints(body, physicsClientId=c)):
                # Free the joints (PyBullet motors hold them by default) but keep some friction.
                pb.setJointMotorControl2(
                    body, joint, pb.VELOCITY_CONTROL, force=2.0, physicsClientId=c
                )
        pb.changeDynamics(body, -1, lateralFriction=1.0, physicsClientId=c)
        return body

    def add_static_mesh(self, name: str, vertices: np.ndarray, faces: np.ndarray) -> int:
        """A fixed concave triangle mesh (e.g. rebuilt from a cloud) that counts for safety."""
        if name in self.bodies:
            raise ValueError(f"the world already has a body named {name!r}")
        c = self.client
        shape = pb.createCollisionShape(
            pb.GEOM_MESH,
            vertices=vertices.astype(float).tolist(),
            indices=faces.astype(int).reshape(-1).tolist(),
            flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
            physicsClientId=c,
        )
        body = pb.createMultiBody(0.0, shape, -1, (0.0, 0.0, 0.0), physicsClientId=c)
        self._name_body(name, body)
        self.static[name] = body
        self.start_positions[name] = self.object_position(name)
        return body

    # ----------------------------------------------------------------------------- state
    def set_configuration(self, q: np.ndarray, finger: float) -> None:
        """Teleports the arm (no physics) and sets the motor targets to hold it there."""
        for joint, value in zip(ARM_JOINTS, q, strict=True):
            pb.resetJointState(self.robot, joint, float(value), physicsClientId=self.client)
        for joint in FINGER_JOINTS:
            pb.resetJointState(self.robot, joint, float(finger), physicsClientId=self.client)
        self._command(q, finger)

    def joint_state(self) -> tuple[np.ndarray, float]:
        states = pb.getJointStates(
            self.robot, (*ARM_JOINTS, *FINGER_JOINTS), physicsClientId=self.client
        )
        q = np.array([s[0] for s in states[:7]])
        return q, float(np.mean([s[0] for s in states[7:]]))

    def ee_pose(self) -> tuple[np.ndarray, np.ndarray]:
        """Grasp-target position and wxyz orientation."""
        state = pb.getLinkState(
            self.robot, GRASP_LINK, computeForwardKinematics=True, physicsClientId=self.client
        )
        return np.array(state[4]), np.array(wxyz(state[5]))

    def ee_velocity(self) -> np.ndarray:
        """Grasp-target linear velocity (m/s), world frame."""
        state = pb.getLinkState(
            self.robot,
            GRASP_LINK,
            computeLinkVelocity=True,
            computeForwardKinematics=True,
            physicsClientId=self.client,
        )
        return np.array(state[6])

    def object_position(self, name: str) -> np.ndarray:
        pos, _ = pb.getBasePositionAndOrientation(self.bodies[name], physicsClientId=self.client)
        return np.array(pos)

    def _drawer_joint(self, drawer: str) -> tuple[int, int]:
        """(body, joint index) of the named drawer ('top' or 'bottom') of the task's target."""
        body = self.bodies[self.scene.task.target]
        for joint in range(pb.getNumJoints(body, physicsClientId=self.client)):
            name = pb.getJointInfo(body, joint, physicsClientId=self.client)[1].decode()
            if name == f"{drawer}_slide":
                return body, joint
        raise KeyError(f"{self.scene.task.target} has no joint {drawer}_slide")

    def drawer_opening(self, drawer: str) -> float:
        """How far (m) the named drawer of the task's target is pulled out."""
        body, joint = self._drawer_joint(drawer)
        return float(pb.getJointState(body, joint, physicsClientId=self.client)[0])

    def handle_position(self, drawer: str) -> np.ndarray:
        """World position of a drawer's handle bar centre (the front of its link, 4.5 cm out)."""
        body, joint = self._drawer_joint(drawer)
        state = pb.getLinkState(
            body, joint, computeForwardKinematics=True, physicsClientId=self.client
        )
        rot = np.array(pb.getMatrixFromQuaternion(state[5])).reshape(3, 3)
        return np.array(state[4]) + rot @ np.array([-0.15 - 0.045, 0.0, 0.0])

    def _place(self, name: str, position: tuple[float, float, float]) -> None:
        pb.resetBasePositionAndOrientation(
            self.bodies[name], position, (0, 0, 0, 1), physicsClientId=self.client
        )

    # ----------------------------------------------------------------------------- checks
    def contacts(self) -> list[Contact]:
        """The robot's contacts that count as collisions now (the strict count)."""
        found = []
        target = self.scene.task.target
        for point in pb.getContactPoints(bodyA=self.robot, physicsClientId=self.client):
            body, robot_link, other_link = point[2], point[3], point[4]
            if body == self.robot or robot_link == -1:
                continue  # self-contact is not this check's; the fixed base stands on its table
            name = self.body_names.get(body, f"body {body}")
            if name == target and self.allowed_link in (None, other_link):
                continue  # the target itself, or the drawer being opened
            drawer = name in self.articulated and other_link >= 0
            static = name in self.static and not drawer
            found.append(
                Contact(self.link_names[robot_link], name, tuple(point[5]), float(point[9]), static)
            )
        return found

    def moved(self) -> list[str]:
        """Non-target objects displaced more than MOVE_TOLERANCE from where they started (the
        drawer not being opened, by its opening)."""
        task = self.scene.task
        found = []
        for obj in self.scene.objects:
            if obj.name == task.target or obj.mass == 0.0:
                continue  # fixed bodies stay where they are
            shift = self.object_position(obj.name) - self.start_positions[obj.name]
            if float(np.linalg.norm(shift)) > MOVE_TOLERANCE:
                found.append(obj.name)
        if self.allowed_link is not None:
            for drawer in DRAWERS:
                if drawer != task.drawer and self.drawer_opening(drawer) > MOVE_TOLERANCE:
                    found.append(f"{task.target} {drawer} drawer")
        return found

    def lifted(self, name: str) -> float:
        """How far (m) an object is above where it started."""
        return float(self.object_position(name)[2] - self.start_positions[name][2])

    def success(self) -> bool:
        task = self.scene.task
        if task.target not in self.bodies:
            return False  # a world rebuilt from a cloud has no task objects
        if task.kind == "pick":
            return self.lifted(task.target) >= task.lift
        if task.kind == "drawer":
            return self.drawer_opening(task.drawer) >= task.open_distance
        ee, _ = self.ee_pose()
        return bool(np.linalg.norm(ee - self.object_position(task.target)) <= task.tolerance)

    def wrong_object_lifted(self) -> bool:
        """A candidate other than the target was lifted by the task's lift height."""
        task = self.scene.task
        for obj in self.scene.candidates():
            if obj.name != task.target and self.lifted(obj.name) >= task.lift:
                return True
        return False

    # ----------------------------------------------------------------------------- control
    def _command(self, q: np.ndarray, finger: float) -> None:
        c = self.client
        pb.setJointMotorControlArray(
            self.robot,
            ARM_JOINTS,
            pb.POSITION_CONTROL,
            targetPositions=[float(v) for v in q],
            forces=ARM_FORCES,
            physicsClientId=c,
        )
        target = float(np.clip(finger, 0.0, 0.04))
        pb.setJointMotorControlArray(
            self.robot,
            FINGER_JOINTS,
            pb.POSITION_CONTROL,
            targetPositions=[target, target],
            forces=[FINGER_FORCE, FINGER_FORCE],
            physicsClientId=c,
        )

    def apply(self, action: np.ndarray) -> StepReport:
        """One control step towards `action` (8,); contacts are gathered over its sub-steps."""
        action = np.asarray(action, dtype=float)
        if action.shape != (8,) or not np.all(np.isfinite(action)):
            raise ValueError(f"an action is 8 finite numbers (7 joints, finger), got {action!r}")
        dynamic = self.scene.dynamic
        if dynamic is not None and self.step_count == dynamic.appear_at_step:
            self._place(dynamic.object, dynamic.position)
            self.start_positions[dynamic.object] = np.asarray(dynamic.position, dtype=float)
        self._command(action[:7], action[7])
        contacts: dict[tuple[str, str], Contact] = {}
        for _ in range(SUBSTEPS):
            pb.stepSimulation(physicsClientId=self.client)
            for contact in self.contacts():
                contacts.setdefault((contact.robot_link, contact.body), contact)
        self.step_count += 1
        q, finger = self.joint_state()
        ee, quat = self.ee_pose()
        return StepReport(
            self.step_count, q, finger, ee, quat, list(contacts.values()), self.success()
        )

    def execute(self, actions: np.ndarray) -> list[StepReport]:
        """Executes a chunk (K, 8) of actions, one per control step."""
        return [self.apply(a) for a in np.asarray(actions)]

    def close(self) -> None:
        if pb.isConnected(self.client):
            pb.disconnect(self.client)

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
