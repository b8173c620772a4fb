"""The ray-cast cameras (studio.perception.raycast) against geometry and against TinyRenderer.

Analytic: a camera facing a box face head on sees it at the face's distance on every pixel whose
ray meets the face. Against TinyRenderer, on shipped scenes: ids per pixel, the fused cloud the
re-plan uses (within one field voxel both ways), the colour-grounded target, and the masks.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial import cKDTree

from studio.eval.experiments import default_config
from studio.perception import (
    RENDERERS,
    Region,
    camera_points,
    frame_cloud,
    fuse,
    intrinsics,
    project,
    render,
    render_all,
    scene_cloud,
)
from studio.perception.perceive import perceive
from studio.perception.raycast import ROBOT_MASK_LINK, _nearest_per_pixel, raycaster
from studio.sim.scene import Camera, Scene, SceneObject, Task, load_named
from studio.sim.world import GRASP_LINK, World

FACE_X = 0.95  # the wall's front face (its centre at x = 1.0, 0.1 thick)
EYE = (0.3, 0.0, 0.4)  # the camera, level with the wall's centre, looking along +x


@pytest.fixture(scope="module")
def wall() -> Iterator[World]:
    """A red wall 0.6 x 0.6 m facing a camera 0.65 m away; the robot stands behind the camera."""
    scene = Scene(
        name="wall",
        objects=(
            SceneObject(
                "red_wall",
                "box",
                position=(FACE_X + 0.05, 0.0, 0.4),
                role="obstacle",
                size=(0.1, 0.6, 0.6),
                colour=(0.85, 0.15, 0.15, 1.0),
            ),
        ),
        cameras=(Camera("front", EYE, (1.0, 0.0, 0.4), width=64, height=48),),
        task=Task("reach", "reach the red wall", "red_wall"),
    )
    with World(scene) as world:
        yield world


@pytest.fixture(scope="module")
def tabletop() -> Iterator[World]:
    with World(load_named("tabletop", seed=0)) as world:
        yield world


def test_depth_of_a_box_face_seen_head_on_is_its_distance(wall: World) -> None:
    camera = wall.scene.cameras[0]
    frame = render(wall, camera, "raycast")
    K = intrinsics(camera)
    distance = FACE_X - EYE[0]
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    x = (u - K[0, 2]) / K[0, 0] * distance  # camera x (right) is world -y
    y = (v - K[1, 2]) / K[1, 1] * distance  # camera y (down) is world -z
    margin = 1.5 * distance / K[0, 0]  # a pixel and a half at the face
    inside = (np.abs(x) < 0.3 - margin) & (np.abs(y) < 0.3 - margin)
    outside = (np.abs(x) > 0.3 + margin) | (np.abs(y) > 0.3 + margin)
    assert inside.sum() > 500 and outside.sum() > 100
    body = wall.bodies["red_wall"]
    np.testing.assert_allclose(frame.depth[inside], distance, rtol=0, atol=1e-5)
    assert np.all(frame.body_id[inside] == body) and np.all(frame.link_index[inside] == -1)
    assert not np.any(frame.body_id[outside] == body)
    points = camera_points(frame.depth, frame.K, frame.T_world_camera)[inside]
    np.testing.assert_allclose(points[:, 0], FACE_X, atol=1e-5)
    # The face looks along -x; its colour is the visual's rgba shaded as TinyRenderer shades it.
    tiny = render(wall, camera, "tiny")
    np.testing.assert_allclose(tiny.depth[inside], distance, atol=1e-4)
    np.testing.assert_array_equal(frame.rgb[inside], tiny.rgb[inside])


def test_segmentation_gives_body_and_link_ids_as_tinyrenderer(tabletop: World) -> None:
    frames = render_all(tabletop, "raycast")
    tiny = render_all(tabletop, "tiny")
    bodies = {*tabletop.bodies.values(), tabletop.robot, -1}
    for frame, other in zip(frames, tiny, strict=True):
        assert set(np.unique(frame.body_id)) <= bodies
        robot = frame.body_id == tabletop.robot
        assert len(set(np.unique(frame.link_index[robot]))) > 1  # links, not only the body
        assert np.all(frame.link_index[frame.body_id == -1] == -1)
        assert np.all(frame.depth[frame.body_id == -1] == np.float32(frame.far))
        assert np.mean(frame.body_id == other.body_id) > 0.995, frame.name
        assert np.mean(frame.link_index == other.link_index) > 0.995, frame.name
        tiny_robot = np.sum(other.body_id == tabletop.robot)
        assert abs(robot.sum() - tiny_robot) <= 0.02 * tiny_robot, frame.name  # no edges lost
        for obj in tabletop.scene.objects:
            u, v = project(frame.K, frame.T_world_camera, np.asarray(obj.position))
            assert frame.body_id[round(v), round(u)] == tabletop.bodies[obj.name]
            # TinyRenderer's shading: flat for boxes, from the centre for the cylinder post
            both = (frame.body_id == tabletop.bodies[obj.name]) & (other.body_id == frame.body_id)
            gap = np.abs(frame.rgb[both].astype(int) - other.rgb[both]).mean(axis=0)
            assert np.all(gap < 1.0), (frame.name, obj.name, gap)


def _nearest(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return cKDTree(b).query(a)[0]


@pytest.mark.parametrize("name", ["clutter_pick", "multi_choice"])
def test_raycast_cloud_and_target_match_tinyrenderer_within_a_voxel(name: str) -> None:
    """The re-plan's fused cloud (symmetric max of nearest distances) and colour target."""
    config = default_config(name)
    bounds = Region(config.field.lower, config.field.upper)
    voxel = config.field.voxel_size
    with World(load_named(name, seed=1)) as world:
        instruction = world.scene.task.instruction
        seen = {r: perceive(world, bounds, voxel, instruction, r) for r in RENDERERS}
        target = world.object_position(world.scene.task.target)
    ray, tiny = seen["raycast"], seen["tiny"]
    assert len(ray.points) > 50 and len(tiny.points) > 50
    assert _nearest(ray.points, tiny.points).max() <= voxel
    assert _nearest(tiny.points, ray.points).max() <= voxel
    assert ray.target is not None and tiny.target is not None
    assert np.linalg.norm(ray.target - tiny.target) <= voxel
    assert np.linalg.norm(ray.target - target) < 0.03  # the named cube, not another
    assert abs(ray.target_pixels - tiny.target_pixels) <= 0.05 * tiny.target_pixels


@pytest.mark.parametrize("renderer", RENDERERS)
def test_masks_take_out_the_robot_and_the_task_objects(tabletop: World, renderer: str) -> None:
    raw = fuse([frame_cloud(f) for f in render_all(tabletop, renderer)])
    assert raw.body_ids is not None and np.sum(raw.body_ids == tabletop.robot) > 1000
    cloud = scene_cloud(tabletop, voxel_size=0.01, renderer=renderer)
    assert cloud.body_ids is not None and not np.any(cloud.body_ids == tabletop.robot)
    target = tabletop.scene.target
    body = tabletop.bodies[target.name]
    assert np.sum(cloud.body_ids == body) > 20
    removed = scene_cloud(tabletop, voxel_size=0.01, remove=[target.name], renderer=renderer)
    assert removed.body_ids is not None and not np.any(removed.body_ids == body)
    half = np.asarray(target.size) / 2 * math.sqrt(2) + 0.005
    centre = np.asarray(target.position)
    box = Region(tuple(centre - half), tuple(centre + half))
    cut = scene_cloud(tabletop, voxel_size=0.01, remove_inside=[box], renderer=renderer)
    assert not box.contains(cut.points).any() and len(cut) > 100


def test_moved_bodies_are_seen_where_they_went() -> None:
    """The still layer is cast once; a body that moves leaves it and is cast where it is now,
    the arm's moves do not rebuild it; every frame agrees with TinyRenderer's."""
    with World(load_named("tabletop", seed=0)) as world:
        caster = raycaster(world)
        render_all(world, "raycast")
        builds = caster.still_builds
        q, finger = world.joint_state()
        world.set_configuration(q + 0.3, finger)
        for frame, tiny in zip(render_all(world), render_all(world, "tiny"), strict=True):
            assert np.mean(frame.body_id == tiny.body_id) > 0.995
        assert caster.still_builds == builds
        cube = world.bodies[world.scene.target.name]
        moved = world.object_position(world.scene.target.name) + (0.0, 0.12, 0.1)
        pb.resetBasePositionAndOrientation(cube, moved, (0, 0, 0, 1), physicsClientId=world.client)
        frames = render_all(world)
        assert caster.still_builds == builds + 1
        for frame, tiny in zip(frames, render_all(world, "tiny"), strict=True):
            assert np.mean(frame.body_id == tiny.body_id) > 0.995
            mine = frame.body_id == cube
            assert mine.sum() > 20 and np.sum(mine & (tiny.body_id == cube)) > 0.9 * mine.sum()
        cloud = frame_cloud(frames[0])
        cube_points = cloud.points[cloud.body_ids == cube]
        assert np.abs(cube_points - moved).max() < 0.026  # on the 5 cm cube at its new place


def test_the_robot_cast_for_its_mask_only_leaves_every_other_pixel_as_the_full_cast() -> None:
    """robot_mask: the arm's pixels (a moving link's) are the same set as in the full cast, and
    marked so (robot id, ROBOT_MASK_LINK, depth far, black); every other pixel is the same bits,
    also where a moved cube and the arm cover each other."""
    with World(load_named("tabletop", seed=0)) as world:
        caster = raycaster(world)
        cube = world.bodies[world.scene.target.name]
        q0, finger = world.joint_state()
        rng = np.random.default_rng(3)
        borders = 0
        for trial in range(4):
            world.set_configuration(q0 + rng.normal(0.0, 0.2, q0.shape), finger)
            if trial >= 2:  # the cube moves between the hand and a camera: it leaves the
                hand = world.ee_pose()[0]  # still layer, and hides part of the arm there
                eye = np.asarray(world.scene.cameras[trial - 2].position)
                between = hand + 0.12 * (eye - hand) / np.linalg.norm(eye - hand)
                pb.resetBasePositionAndOrientation(
                    cube, between, (0, 0, 0, 1), physicsClientId=world.client
                )
            full = render_all(world)
            masked = render_all(world, robot_mask=True)
            for a, b in zip(full, masked, strict=True):
                arm = (a.body_id == world.robot) & (a.link_index >= 0)
                assert arm.sum() > 100
                np.testing.assert_array_equal(b.link_index == ROBOT_MASK_LINK, arm)
                assert np.all(b.body_id[arm] == world.robot)
                assert np.all(b.depth[arm] == np.float32(b.far)) and not b.valid[arm].any()
                assert np.all(b.rgb[arm] == 0)
                for name in ("rgb", "depth", "body_id", "link_index"):
                    np.testing.assert_array_equal(getattr(a, name)[~arm], getattr(b, name)[~arm])
                mine = a.body_id == cube
                borders += int(np.sum(mine[:, 1:] & arm[:, :-1]) + np.sum(mine[1:] & arm[:-1]))
        assert caster.still_builds >= 2  # the cube was cast as a moving part
        assert borders > 0  # somewhere the cube and the arm meet on the image


def test_the_robot_looked_for_only_where_asked_is_the_full_cast_there() -> None:
    """robot_where: the robot is marked exactly where the full cast has it among the pixels
    asked for (a checkerboard of them here), and the rest shows what lies behind it."""
    with World(load_named("tabletop", seed=0)) as world:
        asked: list[int] = []

        def checkerboard(frame, flat: np.ndarray) -> np.ndarray:
            asked.append(len(flat))
            rows, cols = np.divmod(flat, frame.depth.shape[1])
            return (rows + cols) % 2 == 0

        q0, finger = world.joint_state()
        world.set_configuration(q0 + 0.2, finger)
        full = render_all(world)
        some = render_all(world, robot_mask=True, robot_where=checkerboard)
        for a, b in zip(full, some, strict=True):
            arm = (a.body_id == world.robot) & (a.link_index >= 0)
            rows, cols = np.indices(arm.shape)
            even = (rows + cols) % 2 == 0
            np.testing.assert_array_equal(b.link_index == ROBOT_MASK_LINK, arm & even)
            behind = arm & ~even  # what the robot hides there: never the robot's moving links
            assert behind.sum() > 50 and not np.any(b.link_index[behind] >= 0)
            np.testing.assert_array_equal(b.depth[~arm], a.depth[~arm])
        assert len(asked) == len(full) and min(asked) > 100


@pytest.mark.parametrize("name", ["clutter_pick", "shelf_reach"])
def test_perceive_with_the_robot_looked_for_where_it_matters_is_perceive_on_full_frames(
    name: str,
) -> None:
    """perceive() casts the robot only where hiding a pixel can change the cloud or the target;
    its cloud and target are the same bits as from fully rendered frames, for arm poses over
    the objects and a lifted target (a moving part)."""
    with World(load_named(name, seed=0)) as world:
        config = default_config(name)
        bounds = Region(config.field.lower, config.field.upper)
        instruction, voxel = world.scene.task.instruction, config.field.voxel_size
        _, finger = world.joint_state()
        down = pb.getQuaternionFromEuler((math.pi, 0.0, 0.0))
        places = [np.asarray(o.position) for o in world.scene.objects[:3]]
        target = world.scene.target
        if target is not None:  # lifted out of the field's box: only its colour counts there
            lifted = world.object_position(target.name)
            lifted[2] = bounds.upper[2] + 0.05
            places.append(lifted)
        for trial, place in enumerate(places):
            if trial == 3 and target is not None:  # a moving part from now on
                pb.resetBasePositionAndOrientation(
                    world.bodies[target.name], place, (0, 0, 0, 1), physicsClientId=world.client
                )
            # the hand just above the place: the arm hides what is there from a camera
            q = pb.calculateInverseKinematics(
                world.robot, GRASP_LINK, place + (0.0, 0.0, 0.1), down, physicsClientId=world.client
            )
            world.set_configuration(np.asarray(q[:7]), finger)
            fast = perceive(world, bounds, voxel, instruction)
            slow = perceive(world, bounds, voxel, instruction, frames=render_all(world))
            assert len(slow.points) > 50
            np.testing.assert_array_equal(fast.points, slow.points)
            assert fast.target_pixels == slow.target_pixels
            if slow.target is None:
                assert fast.target is None
            else:
                assert fast.target is not None and fast.target_box is not None
                np.testing.assert_array_equal(fast.target, slow.target)
                assert slow.target_box is not None
                np.testing.assert_array_equal(fast.target_box[0], slow.target_box[0])
                np.testing.assert_array_equal(fast.target_box[1], slow.target_box[1])


def test_an_unknown_renderer_is_refused(tabletop: World) -> None:
    with pytest.raises(ValueError, match="renderer must be one of"):
        render_all(tabletop, "opengl")  # type: ignore[arg-type]


def test_bench_perception_prints_and_writes_its_figures(tmp_path, capsys) -> None:
    from studio.cli import main

    path = tmp_path / "perception.json"
    args = ["bench", "perception", "--repeats", "1", "--scenes", "single_pick"]
    assert main([*args, "--json", str(path)]) == 0
    out = capsys.readouterr().out
    assert "single_pick" in out and "slowest speedup" in out and f"wrote {path}" in out
    report = json.loads(path.read_text())
    scene = report["scenes"]["single_pick"]
    speed, clouds, replan = scene["speed"], scene["clouds"], scene["replan"]
    ratio = speed["tiny"]["median_ms"] / speed["raycast"]["median_ms"]
    assert speed["speedup_of_medians"] == pytest.approx(ratio)
    assert clouds["voxel_size"] == default_config("single_pick").field.voxel_size
    assert clouds["within_one_voxel"] == (clouds["symmetric_max_m"] <= clouds["voxel_size"])
    assert clouds["target"]["raycast"]["nearest_object"] == "red_cube"
    unguided = replan["unguided"]["median_ms"]
    assert replan["guided_raycast_over_unguided"] == pytest.approx(
        replan["guided_raycast"]["median_ms"] / unguided
    )
    assert main([*args, "--json", str(path)]) == 1  # an existing report is kept


def test_a_body_without_visual_shapes_is_not_drawn_by_either_renderer() -> None:
    """add_static_mesh makes a collision-only body; TinyRenderer shows none of it."""
    with World(load_named("tabletop", seed=0)) as world:
        vertices = np.array([[x, y, z] for x in (0.4, 0.5) for y in (0.2, 0.3) for z in (0, 0.3)])
        faces = np.array([[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1]])
        body = world.add_static_mesh("cloud", vertices, faces)
        for renderer in RENDERERS:
            assert all(not np.any(f.body_id == body) for f in render_all(world, renderer))


def test_nearest_per_pixel_keeps_the_least_t_and_the_first_of_a_tie() -> None:
    rng = np.random.default_rng(0)
    pixels = rng.integers(0, 60, 500)
    t = rng.choice(np.float32([0.0, 0.25, 0.5, 1.0, 2.0]), 500)  # ties on most pixels
    t[:20] = np.float32(-0.0)  # equal to 0.0, though its bits are not
    index = np.arange(500) * 3 + 7
    expected = []
    for pixel in np.unique(pixels):
        mine = np.flatnonzero(pixels == pixel)
        expected.append(index[mine[t[mine] == t[mine].min()][0]])
    np.testing.assert_array_equal(_nearest_per_pixel(pixels, t, index), expected)
