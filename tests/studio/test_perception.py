"""Perception against the simulator's own geometry: no mocks, the shipped scenes' analytic shapes.

Surfaces: a box's distance is |SDF| in its yawed frame; a cylinder's (PyBullet's axis is local z)
likewise. The rendered cylinder is a tessellated mesh, about 1 mm inside the true one at worst.
"""

from __future__ import annotations

import math
import re
import struct
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
from scipy.spatial import cKDTree

from studio.perception import (
    RENDERERS,
    Cloud,
    PlyError,
    Region,
    Renderer,
    RGBDFrame,
    apply_scale,
    camera_points,
    capture,
    extrinsics,
    frame_cloud,
    fuse,
    intrinsics,
    lift_pixel,
    metric_scale,
    project,
    projection_matrix,
    read_ply,
    render,
    render_all,
    scene_cloud,
    view_matrix,
    voxel_down_sample,
    write_ply,
)
from studio.perception.cloud import _height_slope, pixel_points
from studio.sim.scene import Camera, Scene, SceneObject, load_named
from studio.sim.world import World

VOXEL = 0.01
SURFACE_TOLERANCE = VOXEL + 0.002
HIDDEN = {"shelf_reach": {"red_cube"}}  # inside the shelf: none of the three cameras sees it


def yaw_rotation(yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def box_distance(p: np.ndarray, centre: np.ndarray, half: np.ndarray, yaw: float) -> np.ndarray:
    """Unsigned distance (N,) from points (N, 3) to the surface of a box yawed about z."""
    q = np.abs((p - centre) @ yaw_rotation(yaw)) - half
    return np.abs(np.linalg.norm(np.maximum(q, 0.0), axis=1) + np.minimum(q.max(axis=1), 0.0))


def cylinder_distance(
    p: np.ndarray, centre: np.ndarray, radius: float, height: float, yaw: float
) -> np.ndarray:
    """Unsigned distance (N,) from points (N, 3) to the surface of an upright cylinder."""
    local = (p - centre) @ yaw_rotation(yaw)
    d = np.stack([np.hypot(local[:, 0], local[:, 1]) - radius, np.abs(local[:, 2]) - height / 2], 1)
    return np.abs(np.linalg.norm(np.maximum(d, 0.0), axis=1) + np.minimum(d.max(axis=1), 0.0))


def object_distance(obj: SceneObject, p: np.ndarray) -> np.ndarray:
    centre = np.asarray(obj.position)
    if obj.shape == "box":
        return box_distance(p, centre, np.asarray(obj.size) / 2, obj.yaw)
    if obj.shape == "cylinder":
        return cylinder_distance(p, centre, obj.radius, obj.height, obj.yaw)
    if obj.shape == "sphere":
        return np.abs(np.linalg.norm(p - centre, axis=1) - obj.radius)
    raise ValueError(f"no analytic surface for {obj.shape}")


def table_distance(scene: Scene, p: np.ndarray) -> np.ndarray:
    half = np.asarray(scene.table_size) / 2
    return box_distance(p, np.asarray(scene.table_centre), half, 0.0)


@pytest.fixture(scope="module")
def world() -> Iterator[World]:
    with World(load_named("tabletop", seed=0)) as w:
        yield w


@pytest.fixture(scope="module")
def frames(world: World) -> list[RGBDFrame]:
    return render_all(world)


@pytest.fixture(scope="module")
def raw(frames: list[RGBDFrame]) -> Cloud:
    return fuse([frame_cloud(f) for f in frames])


@pytest.fixture(scope="module")
def cloud(world: World) -> Cloud:
    return scene_cloud(world, voxel_size=VOXEL)


# ----------------------------------------------------------------------------- cameras
def test_extrinsics_follow_opencv_and_world_up() -> None:
    camera = Camera("c", position=(0.4, 0.8, 0.6), target=(0.5, 0.0, 0.1))
    T = extrinsics(camera)
    R = T[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    assert np.linalg.det(R) == pytest.approx(1.0)
    forward = np.subtract(camera.target, camera.position)
    np.testing.assert_allclose(R[:, 2], forward / np.linalg.norm(forward), atol=1e-12)
    assert abs(R[2, 0]) < 1e-12  # x right stays horizontal
    assert R[2, 1] < 0  # y points down (against world z)
    np.testing.assert_allclose(T[:3, 3], camera.position)


@pytest.mark.parametrize("height", [1.2, -1.2])
def test_camera_looking_along_world_z_gets_another_up(height: float) -> None:
    camera = Camera("down", position=(0.5, 0.0, height), target=(0.5, 0.0, 0.0))
    R = extrinsics(camera)[:3, :3]
    assert np.all(np.isfinite(R))
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, -math.copysign(1.0, height)], atol=1e-12)


def test_pybullet_matrices_match_pybullets_own(world: World) -> None:
    for camera in world.scene.cameras:
        view = pb.computeViewMatrix(camera.position, camera.target, (0.0, 0.0, 1.0))
        np.testing.assert_allclose(view_matrix(camera), view, atol=1e-6)
        fov = pb.computeProjectionMatrixFOV(
            camera.fov_deg, camera.width / camera.height, camera.near, camera.far
        )
        ours = np.array(projection_matrix(camera)).reshape(4, 4, order="F")
        theirs = np.array(fov).reshape(4, 4, order="F")
        # Ours differs only by the half-pixel shift for TinyRenderer's corner sampling.
        np.testing.assert_allclose(ours[:2, 2], [1 / camera.width, 1 / camera.height])
        ours[:2, 2] = 0.0
        np.testing.assert_allclose(ours, theirs, atol=1e-6)


def test_intrinsics_centre_and_vertical_fov() -> None:
    camera = Camera("c", position=(0, 0, 1), target=(1, 0, 1), fov_deg=90.0, width=64, height=48)
    K = intrinsics(camera)
    assert K[0, 0] == K[1, 1] == pytest.approx(24.0)
    assert (K[0, 2], K[1, 2]) == (31.5, 23.5)


def test_frames_hold_every_camera_with_metric_depth(world: World, frames: list[RGBDFrame]) -> None:
    assert [f.name for f in frames] == [c.name for c in world.scene.cameras]
    for frame, camera in zip(frames, world.scene.cameras, strict=True):
        h, w = camera.height, camera.width
        assert frame.rgb.shape == (h, w, 3) and frame.rgb.dtype == np.uint8
        assert frame.depth.shape == (h, w) and frame.depth.dtype == np.float32
        assert frame.body_id.dtype == np.int32 and frame.link_index.dtype == np.int32
        assert np.all(frame.depth[frame.body_id == -1] == np.float32(camera.far))
        assert not frame.valid[frame.body_id == -1].any()
        assert frame.valid[frame.body_id >= 0].all()
        robot_links = set(np.unique(frame.link_index[frame.body_id == world.robot]))
        assert len(robot_links) > 1  # the mask carries link indices as well as body ids


def test_projection_lands_on_the_objects_mask(world: World, frames: list[RGBDFrame]) -> None:
    for frame in frames:
        for obj in world.scene.objects:
            body = world.bodies[obj.name]
            u, v = project(frame.K, frame.T_world_camera, np.asarray(obj.position))
            rows, cols = np.nonzero(frame.body_id == body)
            assert len(rows) > 50, (frame.name, obj.name)
            assert frame.body_id[round(v), round(u)] == body, (frame.name, obj.name)
            if obj.shape == "box" and max(obj.size) <= 0.05:  # small: centroid ~ centre
                assert math.hypot(u - cols.mean(), v - rows.mean()) < 2.0


def test_back_projection_then_projection_returns_the_pixel(frames: list[RGBDFrame]) -> None:
    frame = frames[0]
    points = camera_points(frame.depth, frame.K, frame.T_world_camera)
    rows, cols = np.nonzero(frame.valid)
    uv = project(frame.K, frame.T_world_camera, points[rows, cols])
    np.testing.assert_allclose(uv, np.stack([cols, rows], 1), atol=1e-6)


# ----------------------------------------------------------------------------- clouds
def test_raw_points_lie_on_the_true_surfaces(world: World, raw: Cloud) -> None:
    """Before down-sampling: boxes and the table within 0.1 mm, the tessellated post within 1.5."""
    assert raw.body_ids is not None
    scene = world.scene
    table = raw.points[raw.body_ids == world.table].astype(np.float64)
    assert table_distance(scene, table).max() < 1e-4
    for obj in scene.objects:
        p = raw.points[raw.body_ids == world.bodies[obj.name]].astype(np.float64)
        limit = 1.5e-3 if obj.shape == "cylinder" else 1e-4
        assert object_distance(obj, p).max() < limit, obj.name


@pytest.mark.parametrize("name", ["tabletop", "clutter_pick", "shelf_reach"])
def test_fused_cloud_lies_within_a_voxel_of_the_true_surfaces(name: str) -> None:
    with World(load_named(name, seed=0)) as w:
        cloud = scene_cloud(w, voxel_size=VOXEL)
    assert cloud.body_ids is not None and cloud.points.dtype == np.float32
    scene = w.scene
    table = cloud.points[cloud.body_ids == w.table].astype(np.float64)
    assert len(table) > 1000
    assert np.mean(table_distance(scene, table) <= SURFACE_TOLERANCE) >= 0.99
    centre, half = np.asarray(scene.table_centre[:2]), np.asarray(scene.table_size[:2]) / 2
    top = table[np.all(np.abs(table[:, :2] - centre) < half - VOXEL, axis=1)]
    assert len(top) > 0.9 * len(table)
    assert np.mean(np.abs(top[:, 2]) <= SURFACE_TOLERANCE) >= 0.99
    for obj in scene.objects:
        p = cloud.points[cloud.body_ids == w.bodies[obj.name]].astype(np.float64)
        if obj.name in HIDDEN.get(name, ()) and len(p) == 0:
            continue
        assert len(p) >= 20, obj.name
        within = object_distance(obj, p) <= SURFACE_TOLERANCE
        assert within.mean() >= 0.99, (obj.name, within.mean())


def test_voxel_down_sampling_leaves_one_point_per_voxel(raw: Cloud) -> None:
    down = voxel_down_sample(raw, 0.02)
    assert down.body_ids is not None and raw.body_ids is not None
    assert 0 < len(down) < len(raw) / 10
    assert set(np.unique(down.body_ids)) == set(np.unique(raw.body_ids))
    for body in np.unique(down.body_ids):
        p = down.points[down.body_ids == body]
        nearest, _ = cKDTree(p).query(p, k=2)
        assert np.min(nearest[:, 1]) > 1e-4  # no two points of a body share a voxel
    with pytest.raises(ValueError, match="voxel_size"):
        voxel_down_sample(raw, 0.0)


def test_no_robot_point_survives_the_mask(world: World, raw: Cloud, cloud: Cloud) -> None:
    assert raw.body_ids is not None and cloud.body_ids is not None
    robot = raw.points[raw.body_ids == world.robot]
    assert len(robot) > 1000  # the robot was seen before masking
    assert not np.any(cloud.body_ids == world.robot)
    distance, _ = cKDTree(robot).query(cloud.points)
    near = distance < 0.005
    # Only the table top where the robot's base stands on it comes that close.
    assert np.all(cloud.body_ids[near] == world.table)
    assert np.all(np.abs(cloud.points[near, 2]) < 1e-4)
    assert np.all(np.linalg.norm(cloud.points[near, :2], axis=1) < 0.15)
    kept = scene_cloud(world, voxel_size=VOXEL, keep_robot=True)
    assert kept.body_ids is not None and np.sum(kept.body_ids == world.robot) > 100


def test_removing_the_target_by_body_or_region(world: World, cloud: Cloud) -> None:
    target = world.scene.target
    body = world.bodies[target.name]
    assert cloud.body_ids is not None and np.sum(cloud.body_ids == body) > 20
    for removed in (
        scene_cloud(world, voxel_size=VOXEL, remove=[target.name]),
        scene_cloud(world, voxel_size=VOXEL, remove=[body]),
    ):
        assert removed.body_ids is not None
        assert not np.any(removed.body_ids == body)
        others = cloud.body_ids != body
        np.testing.assert_array_equal(removed.points, cloud.points[others])
    half = np.asarray(target.size) / 2 * math.sqrt(2) + 0.005
    centre = np.asarray(target.position)
    region = Region(tuple(centre - half), tuple(centre + half))
    cut = scene_cloud(world, voxel_size=VOXEL, remove_inside=[region])
    assert cut.body_ids is not None
    assert not np.any(cut.body_ids == body) and not region.contains(cut.points).any()
    for other in set(np.unique(cloud.body_ids)) - {body, world.table}:  # untouched by the box
        np.testing.assert_array_equal(
            cut.points[cut.body_ids == other], cloud.points[cloud.body_ids == other]
        )
    with pytest.raises(ValueError, match="no body named"):
        scene_cloud(world, remove=["unicorn"])


def test_bounds_and_depth_limit_crop(world: World) -> None:
    bounds = Region((0.2, -0.4, -0.01), (0.9, 0.4, 0.3))
    cropped = scene_cloud(world, voxel_size=VOXEL, bounds=bounds)
    assert len(cropped) > 100 and bounds.contains(cropped.points).all()
    near = scene_cloud(world, voxel_size=0.0, max_depth=1.0)
    assert 0 < len(near) < len(scene_cloud(world, voxel_size=0.0))
    cameras = np.array([c.position for c in world.scene.cameras])
    distance = np.linalg.norm(near.points[:, None] - cameras[None], axis=2).min(axis=1)
    assert distance.max() <= 1.0 * 1.5  # depth is along the axis; a ray is at most 1/cos(fov)
    with pytest.raises(ValueError, match="lower <= upper"):
        Region((0.0, 0.0, 1.0), (1.0, 1.0, 0.0))


def test_a_subset_of_pixels_back_projects_to_the_same_bits(frames: list[RGBDFrame]) -> None:
    # The re-plan back-projects only the pixels it keeps; each must be the whole image's point.
    frame = frames[0]
    every = camera_points(frame.depth, frame.K, frame.T_world_camera).reshape(-1, 3)
    rng = np.random.default_rng(0)
    for share in (0.001, 0.3, 0.9):
        flat = np.flatnonzero(rng.random(len(every)) < share)
        subset = pixel_points(frame.depth, frame.K, frame.T_world_camera, flat)
        np.testing.assert_array_equal(subset, every[flat])


def test_a_frame_cloud_cut_while_back_projecting_is_the_full_cloud_cut(
    world: World, frames: list[RGBDFrame]
) -> None:
    for frame in frames:
        full = frame_cloud(frame)
        assert full.body_ids is not None
        table = full.body_ids == world.bodies["table"]
        # A lower face exactly at the height of table points: they lie on it and stay.
        face = float(np.median(full.points[table, 2]))
        box = Region((0.2, -0.4, face), (0.9, 0.4, 0.3))
        on_face = table & (full.points[:, 2] == np.float32(face))
        assert on_face.sum() > 10 and table.sum() > 1000
        cut = frame_cloud(frame, without=[world.robot], within=box)
        keep = (full.body_ids != world.robot) & box.contains(full.points)
        assert 100 < keep.sum() < len(full) and (box.contains(full.points) & on_face).any()
        np.testing.assert_array_equal(cut.points, full.points[keep])
        np.testing.assert_array_equal(cut.colours, full.colours[keep])
        np.testing.assert_array_equal(cut.body_ids, full.body_ids[keep])


def test_a_pixels_height_from_its_slope_is_its_back_projected_height(
    frames: list[RGBDFrame],
) -> None:
    # frame_cloud's cut skips pixels by depth · slope + T[2, 3]; it must be the point's z to
    # far less than its 1e-6 m margin.
    for frame in frames:
        points = camera_points(frame.depth, frame.K, frame.T_world_camera).reshape(-1, 3)
        slope = _height_slope(frame.depth.shape, frame.K, frame.T_world_camera)
        height = frame.depth.reshape(-1).astype(np.float64) * slope + frame.T_world_camera[2, 3]
        assert np.abs(points[:, 2]).max() > 0.5
        np.testing.assert_allclose(height, points[:, 2], rtol=0.0, atol=1e-12)


# ----------------------------------------------------------------------------- lifting
def test_lifting_the_targets_mask_centre_lands_on_it(world: World, frames: list[RGBDFrame]) -> None:
    target = world.scene.target
    body = world.bodies[target.name]
    centre = np.asarray(target.position)
    for frame in frames:
        rows, cols = np.nonzero(frame.body_id == body)
        u, v = cols.mean(), rows.mean()
        assert frame.body_id[round(v), round(u)] == body
        p = lift_pixel(frame, u, v)
        assert np.all(np.abs(p - centre) <= np.asarray(target.size) / 2 + 0.01), frame.name
        assert object_distance(target, p[None])[0] < 0.003, frame.name


def test_lifting_at_an_edge_takes_the_median_and_background_fails(frames: list[RGBDFrame]) -> None:
    frame = frames[2]  # overhead: the table fills the view
    depth = frame.depth.copy()
    depth[100, 100] = 0.01  # a spike: a 5 x 5 median ignores it
    noisy = replace(frame, depth=depth)
    np.testing.assert_allclose(lift_pixel(noisy, 100, 100), lift_pixel(frame, 100, 100))
    empty = replace(frame, depth=np.full_like(depth, frame.far))
    with pytest.raises(ValueError, match="no valid depth"):
        lift_pixel(empty, 10, 10)
    with pytest.raises(ValueError, match="outside"):
        lift_pixel(frame, -3, 10)


def test_metric_scale_recovers_the_metric_cloud(world: World, raw: Cloud) -> None:
    metric = raw.points.astype(np.float64)
    cameras = np.array([c.position for c in world.scene.cameras], dtype=np.float64)
    unknown = 0.2371
    kappa = metric_scale(cameras * unknown, (0, 1), float(np.linalg.norm(cameras[0] - cameras[1])))
    points, positions = apply_scale(kappa, metric * unknown, cameras * unknown)
    np.testing.assert_allclose(points, metric, rtol=0, atol=1e-9)
    np.testing.assert_allclose(positions, cameras, rtol=0, atol=1e-9)
    assert kappa == pytest.approx(1 / unknown, rel=1e-12)


def test_metric_scale_refuses_degenerate_input() -> None:
    cams = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="coincide"):
        metric_scale(np.zeros((2, 3)), (0, 1), 1.0)
    with pytest.raises(ValueError, match="not finite"):
        metric_scale(np.array([[0.0, 0.0, np.nan], [1.0, 0.0, 0.0]]), (0, 1), 1.0)
    with pytest.raises(ValueError, match="real distance"):
        metric_scale(cams, (0, 1), 0.0)
    with pytest.raises(ValueError, match="real distance"):
        metric_scale(cams, (0, 1), float("nan"))
    with pytest.raises(ValueError, match="distinct"):
        metric_scale(cams, (1, 1), 1.0)
    with pytest.raises(ValueError, match="NaN"):
        apply_scale(2.0, np.array([[np.nan, 0.0, 0.0]]), cams)


# ----------------------------------------------------------------------------- .ply files
def test_ply_round_trip_is_exact(cloud: Cloud, tmp_path: Path) -> None:
    path = write_ply(tmp_path / "scene.ply", cloud)
    back = read_ply(path)
    assert back.points.dtype == np.float32 and back.colours.dtype == np.uint8
    np.testing.assert_array_equal(back.points, cloud.points)
    np.testing.assert_array_equal(back.colours, cloud.colours)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["scene.ply"]  # no temp file left
    ascii_path = write_ply(tmp_path / "ascii.ply", cloud, binary=False)
    text = read_ply(ascii_path)
    np.testing.assert_allclose(text.points, cloud.points, rtol=1e-5, atol=1e-6)
    np.testing.assert_array_equal(text.colours, cloud.colours)


def test_ply_refuses_to_overwrite(cloud: Cloud, tmp_path: Path) -> None:
    path = write_ply(tmp_path / "scene.ply", cloud)
    small = cloud.select(np.arange(10))
    with pytest.raises(FileExistsError, match="scene.ply"):
        write_ply(path, small)
    assert len(read_ply(path)) == len(cloud)
    write_ply(path, small, overwrite=True)
    assert len(read_ply(path)) == 10


def test_ply_errors_name_the_file(cloud: Cloud, tmp_path: Path) -> None:
    garbage = tmp_path / "garbage.ply"
    garbage.write_text("hello\n")
    with pytest.raises(PlyError, match="garbage.ply.*not a .ply"):
        read_ply(garbage)
    truncated = tmp_path / "truncated.ply"
    truncated.write_bytes(write_ply(tmp_path / "full.ply", cloud).read_bytes()[:-100])
    with pytest.raises(PlyError, match="truncated.ply.*truncated"):
        read_ply(truncated)
    short = tmp_path / "short.ply"
    header = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
    short.write_text(header + "property float z\nend_header\n1 2 3\n4 5\n6 7 8\n")
    with pytest.raises(PlyError, match="short.ply"):
        read_ply(short)
    empty = tmp_path / "empty.ply"
    empty.write_text(header.replace("vertex 3", "vertex 0") + "property float z\nend_header\n")
    with pytest.raises(PlyError, match="empty.ply.*no points"):
        read_ply(empty)
    with pytest.raises(FileNotFoundError, match="missing.ply"):
        read_ply(tmp_path / "missing.ply")


def test_ply_rejects_or_drops_nan_points(cloud: Cloud, tmp_path: Path) -> None:
    points = cloud.points[:5].copy()
    points[2, 1] = np.nan
    holed = Cloud(points, cloud.colours[:5])
    with pytest.raises(PlyError, match="nan.ply.*NaN"):
        write_ply(tmp_path / "nan.ply", holed)
    assert not (tmp_path / "nan.ply").exists()
    back = read_ply(write_ply(tmp_path / "nan.ply", holed, nonfinite="drop"))
    np.testing.assert_array_equal(back.points, points[[0, 1, 3, 4]])


def _ascii_with_row(cloud: Cloud, folder: Path, row: int, text: str) -> tuple[Path, int]:
    """An ASCII .ply of `cloud` written by write_ply with vertex row `row` (0-based) replaced by
    `text`: the file and that row's line number in it."""
    path = write_ply(folder / "good.ply", cloud, binary=False, overwrite=True)
    lines = path.read_text().split("\n")
    at = lines.index("end_header") + 1 + row
    lines[at] = text
    bad = folder / "bad_row.ply"
    bad.write_text("\n".join(lines))
    return bad, at + 1


def test_an_ascii_ply_with_one_bad_row_is_refused_naming_its_line(cloud, tmp_path):
    """open3d stopped partway through such a file and kept the rows it had not filled in; the
    reader refuses the whole file and names the row, the same way every time."""
    bad, line = _ascii_with_row(cloud, tmp_path, 2, "0.5 abc 0.1 10 20 30")
    expected = (
        f"{bad}: line {line} (vertex row 3: '0.5 abc 0.1 10 20 30'): y is not a double: 'abc'"
    )
    messages = set()
    for _ in range(3):
        with pytest.raises(PlyError) as caught:
            read_ply(bad)
        messages.add(str(caught.value))
    assert messages == {expected}
    for text, problem in [
        ("0.5 0.2 0.1 10 20 300", "blue is not a uchar: '300'"),
        ("0.5 0.2 0.1 10 20", "too few values, blue is missing"),
        ("0.5 0.2 0.1 10 20 30 7", "1 more values than the header names"),
    ]:
        bad, line = _ascii_with_row(cloud, tmp_path, len(cloud) - 1, text)
        with pytest.raises(PlyError, match=f"bad_row.ply: line {line} .*{re.escape(problem)}"):
            read_ply(bad)
    extra = tmp_path / "good.ply"
    extra.write_text(extra.read_text() + "1 2 3 4 5 6\n")
    with pytest.raises(PlyError, match="good.ply: line .*more rows than the header declares"):
        read_ply(extra)


def test_a_truncated_binary_ply_is_refused_with_the_rows_it_holds(cloud, tmp_path):
    full = write_ply(tmp_path / "full.ply", cloud).read_bytes()
    truncated = tmp_path / "truncated.ply"
    truncated.write_bytes(full[:-30])  # one row is 3 doubles and 3 uchars: 27 bytes
    data = len(full) - full.index(b"end_header\n") - len(b"end_header\n")
    with pytest.raises(PlyError) as caught:
        read_ply(truncated)
    assert str(caught.value) == (
        f"{truncated}: truncated .ply ({len(cloud) - 2} of {len(cloud)} vertex rows: "
        f"{data - 30} data bytes, the header needs {data})"
    )


def test_a_ply_with_faces_and_other_types_reads_back_its_values(tmp_path):
    """Written by hand: float x, y, z, ushort colours, then a face element with a list property
    (which the cloud ignores), big-endian and ASCII."""
    points = np.array([[0.5, -0.25, 1.0], [2.0, 0.125, -3.5], [0.0, 1.5, 0.75]], np.float32)
    colours16 = np.array([[65535, 0, 32896], [257, 514, 771], [0, 65535, 0]])
    header = (
        "ply\nformat {fmt} 1.0\ncomment written by hand\nelement vertex 3\n"
        "property float x\nproperty float y\nproperty float z\n"
        "property ushort red\nproperty ushort green\nproperty ushort blue\n"
        "element face 2\nproperty list uchar int vertex_indices\nend_header\n"
    )
    binary = header.format(fmt="binary_big_endian").encode()
    for p, c in zip(points, colours16, strict=True):
        binary += struct.pack(">fffHHH", *p, *c)
    binary += struct.pack(">B3i", 3, 0, 1, 2) + struct.pack(">B4i", 4, 0, 1, 2, 0)
    text = header.format(fmt="ascii") + "".join(
        f"{p[0]!r} {p[1]!r} {p[2]!r} {c[0]} {c[1]} {c[2]}\n"
        for p, c in zip(points.tolist(), colours16.tolist(), strict=True)
    )
    text += "3 0 1 2\n4 0 1 2 0\n"
    (tmp_path / "big.ply").write_bytes(binary)
    (tmp_path / "text.ply").write_text(text)
    for name in ("big.ply", "text.ply"):
        back = read_ply(tmp_path / name)
        np.testing.assert_array_equal(back.points, points)
        np.testing.assert_array_equal(back.colours, [[255, 0, 128], [1, 2, 3], [0, 255, 0]])
    (tmp_path / "cut.ply").write_bytes(binary[:-3])  # the last face's last index cut short
    with pytest.raises(PlyError, match="cut.ply: truncated .ply .face rows end past the data"):
        read_ply(tmp_path / "cut.ply")
    (tmp_path / "bad_face.ply").write_text(text.replace("4 0 1 2 0", "4 0 1 x 0"))
    with pytest.raises(PlyError, match="line 18 .face row 2: '4 0 1 x 0'.: vertex_indices is not"):
        read_ply(tmp_path / "bad_face.ply")


def test_capture_writes_the_scene_cloud(tmp_path: Path) -> None:
    out = tmp_path / "tabletop.ply"
    count = capture("tabletop", 0, out, voxel_size=0.02)
    assert count > 1000 and len(read_ply(out)) == count
    with pytest.raises(FileExistsError):
        capture("tabletop", 0, out)


@pytest.mark.parametrize("renderer", RENDERERS)
def test_render_of_a_straight_down_camera(world: World, renderer: Renderer) -> None:
    camera = Camera("down", position=(0.5, 0.0, 1.0), target=(0.5, 0.0, 0.0), width=64, height=48)
    frame = render(world, camera, renderer)
    rows, cols = np.nonzero(frame.body_id == world.table)
    table = camera_points(frame.depth, frame.K, frame.T_world_camera)[rows, cols]
    assert len(table) > 100 and np.abs(table[:, 2]).max() < 1e-4
