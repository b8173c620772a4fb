"""The PyBullet world against its own physics: rest, contacts, scripted picks, drawers, reach.

Motions are scripted with the demonstrator's IK (studio.sim.expert) and executed through
World.apply, so every success or contact below is what the simulator did, not what the script
intended. Surfaces: the table and boxes are |SDF| of a (yawed) box, the post that of an upright
cylinder.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import replace

import numpy as np
import pybullet as pb
import pytest
import torch
from scipy.spatial.transform import Rotation

from studio.paths import scenes_dir
from studio.sim.expert import (
    DRAWER_PITCH,
    LIFT_HEIGHT,
    OPEN,
    InverseKinematics,
    drawer_waypoints,
    joint_trajectory,
    pick_waypoints,
    top_down,
)
from studio.sim.scene import Scene, from_json, load_named, shipped_scenes
from studio.sim.world import HIDDEN, Contact, StepReport, World

HOLD_STEPS = 5
HAND_LINKS = {"panda_hand", "panda_leftfinger", "panda_rightfinger"}


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread() -> Iterator[None]:
    """The IK's batches are tiny: with several threads (and a training run beside us) torch spends
    its time handing work between them, about ten times slower than one thread."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def ik() -> InverseKinematics:
    return InverseKinematics()


# ----------------------------------------------------------------------------- helpers
def hold_action(world: World) -> np.ndarray:
    q, finger = world.joint_state()
    return np.append(q, finger)


def run(world: World, actions: np.ndarray) -> list[StepReport]:
    return [world.apply(a) for a in actions]


def straight_line(
    world: World,
    ik: InverseKinematics,
    start: np.ndarray,
    end: np.ndarray,
    rotation: Rotation,
    steps: int = 15,
) -> list[StepReport]:
    """Teleports the arm to an IK solution at `start`, then moves the grasp frame straight to
    `end` (fingers open), one IK solve and one control step per waypoint."""
    q = ik.solve_global(start, rotation, world.joint_state()[0], seeds=8)
    world.set_configuration(q, OPEN)
    reports = []
    for s in np.linspace(0.0, 1.0, steps + 1)[1:]:
        q = ik.solve(start + s * (end - start), rotation, q)
        reports.append(world.apply(np.append(q, OPEN)))
    return reports


def contacts_of(reports: list[StepReport]) -> list[Contact]:
    return [c for r in reports for c in r.contacts]


def box_sdf(p: np.ndarray, centre, size, yaw: float = 0.0) -> np.ndarray:
    """Signed distance (N,) of points (N, 3) to a box of edges `size` yawed about z."""
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    d = np.abs((p - np.asarray(centre)) @ rot) - np.asarray(size) / 2
    return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)


def cylinder_sdf(p: np.ndarray, centre, radius: float, height: float) -> np.ndarray:
    """Signed distance (N,) of points (N, 3) to an upright cylinder."""
    local = p - np.asarray(centre)
    d = np.stack([np.hypot(local[:, 0], local[:, 1]) - radius, np.abs(local[:, 2]) - height / 2], 1)
    return np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0)


def dynamic_free() -> Scene:
    """The dynamic scene without its dynamic entry: the intruder stays parked far away."""
    doc = json.loads((scenes_dir() / "dynamic.json").read_text())
    del doc["dynamic"]
    return from_json(doc, "dynamic.json without 'dynamic'")


def lift_of(world: World, name: str) -> float:
    return float(world.object_position(name)[2] - world.start_positions[name][2])


# ----------------------------------------------------------------------------- rest
@pytest.mark.parametrize("name", shipped_scenes())
def test_every_scene_starts_at_rest_with_nothing_touching_the_robot(name: str) -> None:
    """Objects stand where the scene puts them and stay (< 1 mm); the arm holds its start pose;
    PyBullet finds no contact at all on the robot (not only none with static bodies)."""
    scene = load_named(name)
    with World(scene) as world:
        for obj in scene.objects:
            if scene.dynamic is None or obj.name != scene.dynamic.object:
                np.testing.assert_allclose(world.start_positions[obj.name], obj.position, atol=1e-9)
        q0, _ = world.joint_state()
        np.testing.assert_allclose(q0, scene.start_q, atol=1e-12)
        for report in run(world, [hold_action(world)] * HOLD_STEPS):
            assert report.contacts == []
            assert not report.success
            assert pb.getContactPoints(bodyA=world.robot, physicsClientId=world.client) == ()
        for obj in scene.objects:
            if scene.dynamic is None or obj.name != scene.dynamic.object:
                drift = np.linalg.norm(world.object_position(obj.name) - obj.position)
                assert drift < 1e-3, (obj.name, drift)
        q, _ = world.joint_state()
        assert np.abs(q - q0).max() < 1e-3
        if scene.task.kind == "drawer":
            assert abs(world.drawer_opening("top")) < 1e-3
            assert abs(world.drawer_opening("bottom")) < 1e-3


# ----------------------------------------------------------------------------- contacts
DOWN = top_down(0.0)
TABLE_PRESS = (np.array([0.45, 0.0, 0.12]), np.array([0.45, 0.0, -0.02]))
POST_SWEEP = (np.array([0.35, -0.15, 0.15]), np.array([0.35, -0.32, 0.15]))


def test_pressing_down_into_the_table_is_reported_at_its_top(ik: InverseKinematics) -> None:
    scene = load_named("tabletop")
    with World(scene) as world:
        found = contacts_of(straight_line(world, ik, *TABLE_PRESS, DOWN))
    assert found, "the fingers were driven 2 cm into the table"
    assert {c.body for c in found} == {"table"}
    assert {c.robot_link for c in found} <= HAND_LINKS
    points = np.array([c.position for c in found])
    sdf = box_sdf(points, scene.table_centre, scene.table_size)
    assert np.abs(sdf).max() < 0.01, sdf
    assert np.abs(points[:, 2]).max() < 0.01  # on the top face
    assert np.linalg.norm(points[:, :2] - TABLE_PRESS[1][:2], axis=1).max() < 0.08


def test_the_same_descent_in_free_space_touches_nothing(ik: InverseKinematics) -> None:
    lift = np.array([0.0, 0.0, 0.2])
    with World(load_named("tabletop")) as world:
        reports = straight_line(world, ik, TABLE_PRESS[0] + lift, TABLE_PRESS[1] + lift, DOWN)
        assert contacts_of(reports) == []
        # It did move the whole way: the grasp frame ends at the free-space end point.
        assert np.linalg.norm(reports[-1].ee_pos - (TABLE_PRESS[1] + lift)) < 0.01


def test_sweeping_into_the_post_is_reported_on_its_surface(ik: InverseKinematics) -> None:
    scene = load_named("tabletop")
    post = scene.object("grey_post")
    with World(scene) as world:
        found = contacts_of(straight_line(world, ik, *POST_SWEEP, DOWN))
    assert found, "the hand was swept through the post"
    assert {c.body for c in found} == {"grey_post"}
    assert all(c.robot_link.startswith("panda_link") or c.robot_link in HAND_LINKS for c in found)
    assert "panda_link0" not in {c.robot_link for c in found}
    points = np.array([c.position for c in found])
    sdf = cylinder_sdf(points, post.position, post.radius, post.height)
    assert np.abs(sdf).max() < 0.005, sdf


def test_the_same_sweep_above_the_post_touches_nothing(ik: InverseKinematics) -> None:
    lift = np.array([0.0, 0.0, 0.3])  # grasp frame at 0.45 m, the post's top at 0.30 m
    with World(load_named("tabletop")) as world:
        reports = straight_line(world, ik, POST_SWEEP[0] + lift, POST_SWEEP[1] + lift, DOWN)
        assert contacts_of(reports) == []
        assert np.linalg.norm(reports[-1].ee_pos - (POST_SWEEP[1] + lift)) < 0.01


def test_the_fixed_base_on_the_table_is_never_reported() -> None:
    """The base is sunk 1 cm into the table top (its box overlaps the table): still no report."""
    doc = json.loads((scenes_dir() / "tabletop.json").read_text())
    doc["robot"]["position"] = [0.0, 0.0, -0.01]
    with World(from_json(doc, "tabletop, base sunk 1 cm")) as world:
        low, high = pb.getAABB(world.robot, -1, physicsClientId=world.client)
        assert low[2] < 0.0 < high[2]  # reaches below the table top (z = 0)
        for report in run(world, [hold_action(world)] * HOLD_STEPS):
            assert report.contacts == []


# ----------------------------------------------------------------------------- picking
PICKS = [
    ("multi_choice", "red_cube"),
    ("multi_choice", "green_cube"),
    ("multi_choice", "blue_cube"),
    ("single_pick", "red_cube"),
    ("tabletop", "red_cube"),
    ("dynamic_free", "red_cube"),
]


def pick_scene(name: str) -> Scene:
    return dynamic_free() if name == "dynamic_free" else load_named(name)


@pytest.mark.parametrize(("name", "picked"), PICKS)
def test_scripted_pick_lifts_the_object_and_success_means_the_target(
    name: str, picked: str, ik: InverseKinematics
) -> None:
    """The scripted pick holds `picked` LIFT_HEIGHT up without touching static bodies; success()
    holds only when it is the task's target, wrong_object_lifted() only when it is not. Under the
    strict count, holding a cube other than the target is itself a collision with that cube."""
    scene = pick_scene(name)
    with World(scene) as world:
        assert not world.success() and not world.wrong_object_lifted()
        reports = run(world, joint_trajectory(world, pick_waypoints(world, picked), ik))
        found = contacts_of(reports)
        assert not any(c.static for c in found)
        if picked == scene.task.target:
            assert found == [] and world.moved() == []
        else:
            assert {c.body for c in found} == {picked}
            assert {c.robot_link for c in found} <= HAND_LINKS
            assert world.moved() == [picked]
        assert lift_of(world, picked) == pytest.approx(LIFT_HEIGHT, abs=0.02)
        for other in scene.candidates():
            if other.name != picked:
                moved = world.object_position(other.name) - world.start_positions[other.name]
                assert np.linalg.norm(moved) < 0.005, other.name
        is_target = picked == scene.task.target
        assert world.success() == is_target
        assert reports[-1].success == is_target
        assert world.wrong_object_lifted() == (not is_target)


@pytest.mark.parametrize("seed", range(4))
def test_scripted_grasp_turns_the_wrist_at_most_an_eighth_of_a_turn(seed: int) -> None:
    """grasp_yaw picks, of the cube's four face-aligned yaws, the one closest to the hand's: the
    grasp orientation is then within π/4 of the hand's current one (no wrist wrap)."""
    scene = load_named("multi_choice", seed)
    with World(scene) as world:
        _, quat = world.ee_pose()
        hand = Rotation.from_quat(np.roll(quat, -1))
        for obj in scene.candidates():
            grasp = pick_waypoints(world, obj.name)[0].rotation
            turn = (grasp * hand.inv()).magnitude()
            assert turn <= math.pi / 4 + 1e-3, (obj.name, obj.yaw, turn)


def test_pick_checks_are_python_bools() -> None:
    """success() and wrong_object_lifted() are annotated bool: metrics built from them must
    serialise to JSON (numpy.bool_ does not)."""
    with World(load_named("single_pick")) as world:
        report = world.apply(hold_action(world))
        for value in (world.success(), world.wrong_object_lifted(), report.success):
            assert type(value) is bool, type(value)
        json.dumps({"success": world.success()})


# ----------------------------------------------------------------------------- drawers
@pytest.mark.parametrize("task_drawer", ["top", "bottom"])
@pytest.mark.parametrize("opened", ["top", "bottom"])
def test_scripted_drawer_opens_it_and_success_means_the_tasks_drawer(
    opened: str, task_drawer: str, ik: InverseKinematics
) -> None:
    """The scripted motion pulls the handle of `opened` past open_distance (the other drawer stays
    shut); the fingers do touch the drawer, which is not a collision when it is the task's drawer
    and is one (with the cabinet, and a moved drawer) when it is the other."""
    base = load_named("drawer")
    scene = replace(base, task=replace(base.task, drawer=task_drawer))
    other = "bottom" if opened == "top" else "top"
    with World(scene) as world:
        cabinet = world.bodies["cabinet"]
        touched_drawer = False
        reports = []
        for action in joint_trajectory(
            world, drawer_waypoints(world, opened), ik, joint_transit=True
        ):
            reports.append(world.apply(action))
            points = pb.getContactPoints(world.robot, cabinet, physicsClientId=world.client)
            touched_drawer |= any(p[4] >= 0 for p in points)
        assert touched_drawer
        found = contacts_of(reports)
        assert not any(c.static for c in found)  # the lenient count allows every drawer
        if opened == task_drawer:
            assert found == [] and world.moved() == []
        else:
            assert found and {c.body for c in found} == {"cabinet"}
            assert world.moved() == [f"cabinet {opened} drawer"]
        assert world.drawer_opening(opened) >= scene.task.open_distance
        assert world.drawer_opening(other) < 0.005
        assert world.success() == (opened == task_drawer)
        assert not reports[0].success


# ----------------------------------------------------------------------------- reaching
def front_reach() -> Rotation:
    """Grasp z pointing +x, DRAWER_PITCH below horizontal (as the drawer motion approaches)."""
    ready = Rotation.from_matrix(np.diag([1.0, -1.0, -1.0]))
    return Rotation.from_euler("y", DRAWER_PITCH - math.pi / 2) * ready


def test_reaching_into_the_shelf_succeeds_only_within_tolerance(ik: InverseKinematics) -> None:
    """From the front, into the shelf, the grasp frame reaches the cube centre without touching
    the shelf: success() turns True on arrival. Placed along the approach just inside and just
    outside `tolerance`, success() reads True and then False."""
    scene = load_named("shelf_reach")
    tolerance = scene.task.tolerance
    rotation = front_reach()
    inward = rotation.apply([0.0, 0.0, 1.0])
    with World(scene) as world:
        cube = world.object_position("red_cube")
        assert np.linalg.norm(world.ee_pose()[0] - cube) > 0.3
        assert not world.success()
        reports = straight_line(world, ik, cube - 0.15 * inward, cube, rotation, steps=12)
        assert contacts_of(reports) == []
        assert not reports[0].success
        assert reports[-1].success and world.success()
        assert np.linalg.norm(reports[-1].ee_pos - cube) < 0.01
        np.testing.assert_allclose(world.object_position("red_cube"), cube, atol=1e-3)

        q = world.joint_state()[0]
        for distance, expected in [(tolerance - 0.005, True), (tolerance + 0.005, False)]:
            q = ik.solve(cube - distance * inward, rotation, q)
            world.set_configuration(q, OPEN)
            reached = np.linalg.norm(world.ee_pose()[0] - cube)
            assert reached == pytest.approx(distance, abs=5e-4)
            assert world.success() == expected, (distance, reached)


# ----------------------------------------------------------------------------- dynamic obstacle
def test_dynamic_obstacle_is_hidden_until_its_step_then_in_place() -> None:
    scene = load_named("dynamic")
    dynamic = scene.dynamic
    assert dynamic is not None
    with World(scene) as world:
        action = hold_action(world)
        for step in range(dynamic.appear_at_step + 4):
            assert world.step_count == step
            report = world.apply(action)
            where = world.object_position(dynamic.object)
            if step < dynamic.appear_at_step:
                np.testing.assert_allclose(where, HIDDEN, atol=1e-9)
            else:
                np.testing.assert_allclose(where, dynamic.position, atol=1e-9)
            assert report.step == step + 1
            assert report.contacts == []


# ----------------------------------------------------------------------------- actions
@pytest.mark.parametrize(
    "bad",
    [
        np.zeros(7),
        np.zeros(9),
        np.zeros((1, 8)),
        np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, np.nan, 0.04]),
        np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785, np.inf]),
    ],
    ids=["7", "9", "1x8", "nan", "inf"],
)
def test_apply_rejects_a_malformed_action_without_stepping(bad: np.ndarray) -> None:
    with World(load_named("single_pick")) as world:
        q, _ = world.joint_state()
        with pytest.raises(ValueError, match="8 finite numbers"):
            world.apply(bad)
        assert world.step_count == 0
        np.testing.assert_array_equal(world.joint_state()[0], q)


def test_execute_runs_one_step_per_action() -> None:
    with World(load_named("single_pick")) as world:
        reports = world.execute(np.stack([hold_action(world)] * 3))
    assert [r.step for r in reports] == [1, 2, 3]


# ----------------------------------------------------------------------------- the strict count
def test_sweeping_through_a_neighbour_cube_is_a_collision_the_lenient_count_misses(
    ik: InverseKinematics,
) -> None:
    """The fingers swept sideways through a cube that is not the target: every contact is with
    that cube, none is static (the old count saw nothing), and the cube is reported as moved."""
    scene = load_named("multi_choice")
    neighbour = scene.object("green_cube")
    assert neighbour.name != scene.task.target
    centre = np.asarray(neighbour.position)
    start, end = centre + [0.0, -0.15, 0.03], centre + [0.0, 0.15, 0.03]
    with World(scene) as world:
        found = contacts_of(straight_line(world, ik, start, end, DOWN))
        shift = np.linalg.norm(world.object_position(neighbour.name) - centre)
        moved = world.moved()
    assert found and {c.body for c in found} == {neighbour.name}
    assert not any(c.static for c in found)
    assert shift > 0.02 and moved == [neighbour.name]


def test_touching_only_the_target_is_no_collision(ik: InverseKinematics) -> None:
    """The same sweep through the task's target: contacts with it are allowed, and it is not a
    non-target object, so its being pushed is not reported as moved."""
    scene = load_named("multi_choice")
    centre = np.asarray(scene.target.position)
    start, end = centre + [0.0, -0.15, 0.03], centre + [0.0, 0.15, 0.03]
    with World(scene) as world:
        reports = straight_line(world, ik, start, end, DOWN)
        touched = pb.getContactPoints(
            world.robot, world.bodies[scene.task.target], physicsClientId=world.client
        )
        shift = np.linalg.norm(world.object_position(scene.task.target) - centre)
        assert contacts_of(reports) == [] and world.moved() == []
    assert shift > 0.02 or touched, "the sweep did reach the target"
