"""RGB-D + segmentation by ray casting the world's geometry (open3d's RaycastingScene, Embree).

A fast stand-in for PyBullet's TinyRenderer with the same cameras (one ray through each pixel
centre of `intrinsics`, posed by `extrinsics`), the same RGBDFrame (metric depth along the optical
axis, body id and link index per pixel) and TinyRenderer's colours: the visual's rgba times its
texture, shaded with 0.6 ambient + 0.35 diffuse + 0.05 specular under PyBullet's default light
from (-50, 30, 100), truncated to bytes; white where nothing is hit.

Where the speed comes from: the meshes are built once per world. Every (body, link) with visual
shapes is one part (its meshes in the link's frame). A capture reads the link poses from PyBullet.
Parts that have not moved since the last build form the still layer: one world-frame scene whose
hits per camera (depth, ids, colour) are kept until one of its parts moves. Parts that move (the
robot's links from the start; any other once it has moved) share one scene built once, each in its
own frame shifted SPACING metres from the others; every capture moves the rays of the pixels a
part's bounding box projects to into that part's shifted frame (a rigid motion keeps the ray
parameter t) and casts all cameras' rays in one call. Each pixel keeps its nearest hit, so the
images are those of one cast against everything at its current pose.

Perception wants the robot only to take it out: with `robot_mask` its links are cast by an
any-hit test bounded by what else each pixel sees (Embree's occlusion query, no nearest part, no
normals, no shading), and their pixels carry the robot's id and nothing else; with `robot_where`
only at the pixels the caller says can matter.

Rays start on the near plane, as TinyRenderer clips there; a direction has unit z in the camera
frame, so t + near is the depth along the optical axis. PyBullet's quaternions are xyzw.
"""

from __future__ import annotations

import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as pb

from studio.perception.cameras import RGBDFrame, extrinsics, intrinsics
from studio.perception.meshes import Part, pose_matrix, world_parts
from studio.perception.open3d_import import o3d
from studio.sim.scene import Camera
from studio.sim.world import World

# TinyRenderer's lighting with PyBullet's defaults, z up (TinyRendererVisualShapeConverter).
LIGHT_DIRECTION = np.array([-50.0, 30.0, 100.0]) / np.linalg.norm([-50.0, 30.0, 100.0])
AMBIENT, DIFFUSE, SPECULAR = 0.6, 0.35, 0.05
WORLD_Z = np.array([0.0, 0.0, 1.0])
SPECULAR_POWER = 2.0  # TinyRenderer's Model::specular without a specular map
BACKGROUND_RGB = 255  # TinyRenderer's clear colour, white
STILL = 1e-6  # metres (and rotation-matrix entries): a pose that changed less has not moved
MISS = np.uint32(0xFFFFFFFF)  # open3d's INVALID_ID
# One thread: as fast as two on these busy 2-core machines, and eval runs a process per core.
CAST_THREADS = 1
EDGE = 1e-3  # pixels of slack on a part's projected box
SPACING = 100.0  # metres between the moving parts' places in their shared scene
ROBOT_MASK_LINK = -2  # the link index of a robot pixel cast for its mask only
# (frame without the robot's moving links, pixels they may cover) -> which to look for it at
RobotWhere = Callable[[RGBDFrame, np.ndarray], np.ndarray]


@dataclass
class _Rays:
    """A camera's rays in the world frame, one per pixel, row-major."""

    K: np.ndarray
    T_world_camera: np.ndarray
    T_camera_world: np.ndarray
    origins: np.ndarray  # (N, 3) float32 on the near plane: eye + near * directions
    directions: np.ndarray  # (N, 3) float32, unit z in the camera frame
    near: float
    reach: float  # metres: the farthest ray origin from the eye


@dataclass
class _Hits:
    """What one camera's rays hit: per pixel, row-major."""

    t: np.ndarray  # (N,) float32 from the near plane, inf for none
    rgb: np.ndarray  # (N, 3) uint8
    depth: np.ndarray  # (N,) float32 along the optical axis, `far` for none
    body: np.ndarray  # (N,) int32, -1 for none
    link: np.ndarray  # (N,) int32, -1 for the base and for none


@dataclass
class _CameraSet:
    """Cameras rendered together: their rays concatenated, camera c's from starts[c]."""

    rays: list[_Rays]
    starts: np.ndarray  # (C + 1,) int64
    origins: np.ndarray  # (N, 3) float32
    directions: np.ndarray  # (N, 3) float32
    limits: np.ndarray  # (N,) float32: each ray's range, far - near of its camera


_MOVING_SCENES: dict[tuple, tuple[Any, np.ndarray]] = {}
CACHED_SCENES = 4  # moving-part scenes kept across worlds (the robot's is the same in each)


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) row-wise dot products of (N, 3) with (N, 3) or with one (3,)."""
    return np.einsum("ij,ij->i", a, b) if b.ndim == 2 else a @ b


def _facing(normals: np.ndarray, directions: np.ndarray) -> np.ndarray:
    """Triangle normals (N, 3), unit already (open3d normalises Embree's), turned to face the
    eye whatever a mesh's winding (rays `directions` (N, 3) in the same frame)."""
    return normals * np.where(_dots(normals, directions) > 0.0, -1.0, 1.0)[:, None]


def _shade(
    face_rgb: np.ndarray,
    normals: np.ndarray,
    light: np.ndarray = LIGHT_DIRECTION,
    up: np.ndarray = WORLD_Z,
) -> np.ndarray:
    """(N, 3) uint8: TinyRenderer's ambient + diffuse + specular on base colours (N, 3).

    `normals` (N, 3) unit, and in their frame the light direction and world z, (3,) or one per
    ray (N, 3): a part's own frame saves rotating every normal out of it.
    """
    lambert = _dots(normals, light)
    # TinyRenderer's specular: the world z of the light's reflection about the normal
    reflected_z = 2.0 * lambert * _dots(normals, up) - LIGHT_DIRECTION[2]
    shade = AMBIENT + DIFFUSE * np.maximum(lambert, 0.0)
    shade += SPECULAR * np.maximum(reflected_z, 0.0) ** SPECULAR_POWER
    return np.minimum(np.floor(face_rgb * shade[:, None]), 255.0).astype(np.uint8)


def _scene(parts: list[Part], transforms: list[np.ndarray]) -> Any:
    """One scene with each part, moved by its transform, as one geometry (ids in order)."""
    scene = o3d.t.geometry.RaycastingScene()
    for part, T in zip(parts, transforms, strict=True):
        vertices = (part.vertices @ T[:3, :3].T + T[:3, 3]).astype(np.float32)
        scene.add_triangles(o3d.core.Tensor(vertices), o3d.core.Tensor(part.faces))
    return scene


def _apart(count: int) -> np.ndarray:
    """(count, 3) origins SPACING apart on a grid about the world origin, one per moving part."""
    side = max(int(np.ceil(count ** (1 / 3))), 1)
    grid = np.array([(i % side, (i // side) % side, i // side**2) for i in range(count)], float)
    return (grid - (side - 1) / 2.0) * SPACING


def _nearest_per_pixel(pixels: np.ndarray, t: np.ndarray, index: np.ndarray) -> np.ndarray:
    """`index` (N,) reduced to one entry per distinct pixel of `pixels` (N,): the one of least
    `t` (N,) float32 >= 0, a tie to the first; in increasing pixel order.

    One stable sort on (pixel, t): a non-negative float's bits order as its value does, so the
    key packs both in one integer (np.minimum.at and np.unique took a fifth of a capture).
    """
    t_bits = (t.astype(np.float32) + np.float32(0.0)).view(np.uint32)  # + 0 turns -0 into 0
    key = (pixels.astype(np.uint64) << np.uint64(32)) | t_bits.astype(np.uint64)
    order = np.argsort(key, kind="stable")
    ordered = pixels[order]
    first = np.empty(len(order), dtype=bool)
    first[:1] = True
    np.not_equal(ordered[1:], ordered[:-1], out=first[1:])
    return index[order[first]]


_RAYS: dict[Camera, _Rays] = {}  # a camera's rays depend on the camera alone: kept across worlds


def camera_rays(camera: Camera) -> _Rays:
    """The camera's rays in the world frame, one per pixel centre of `intrinsics`."""
    if camera not in _RAYS:
        if len(_RAYS) > 32:
            _RAYS.clear()
        K, T = intrinsics(camera), extrinsics(camera)
        v, u = np.mgrid[0 : camera.height, 0 : camera.width]
        x, y = (u.ravel() - K[0, 2]) / K[0, 0], (v.ravel() - K[1, 2]) / K[1, 1]
        d_world = np.column_stack([x, y, np.ones(len(x))]) @ T[:3, :3].T
        reach = camera.near * float(np.linalg.norm(d_world, axis=1).max())
        origins = T[:3, 3] + camera.near * d_world
        _RAYS[camera] = _Rays(
            K,
            T,
            np.linalg.inv(T),
            origins.astype(np.float32),
            d_world.astype(np.float32),
            camera.near,
            reach,
        )
    return _RAYS[camera]


class Raycaster:
    """A world's visual geometry, built once; `render_cameras` poses it and casts the rays.

    The parts that move are cast together in one scene built once: each in its own link frame,
    shifted to its own place SPACING metres from the others, so that a ray moved into one part's
    frame (and shifted with it) cannot reach another part within the camera's range.
    """

    def __init__(self, world: World) -> None:
        self.client = world.client  # not the world itself: the cache holds worlds weakly
        self.robot = world.robot
        ids, self.parts, self._keys = world_parts(world)
        self.bodies = np.array([b for b, _ in ids], dtype=np.int32)
        self.links = np.array([link for _, link in ids], dtype=np.int32)
        self._ids = ids
        counts = [len(p.faces) for p in self.parts]
        self._face_offset = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
        self._face_rgb = np.concatenate([p.face_rgb for p in self.parts])
        self._face_centre = np.concatenate([p.face_centre for p in self.parts])
        self.signature = _signature(world)
        self._com_link: dict[int, np.ndarray] = {}  # each base's T_com_link
        for body in set(self.bodies.tolist()):
            info = pb.getDynamicsInfo(body, -1, physicsClientId=self.client)
            self._com_link[body] = np.linalg.inv(pose_matrix(info[3], info[4]))
        # The robot's links move from the start; anything else joins them once it moves.
        self.moving = [i for i, (b, link) in enumerate(ids) if b == world.robot and link >= 0]
        self._moving_scene: Any = None
        self._offsets = np.zeros((0, 3))
        self._still_poses: dict[int, np.ndarray] | None = None
        self._still_scene: Any = None
        self._still_parts = np.zeros(0, np.int32)  # geometry id -> part index
        self._still_hits: dict[Camera, _Hits] = {}
        self._sets: dict[tuple[Camera, ...], _CameraSet] = {}
        self._lock = threading.Lock()
        self.still_builds = 0  # how often the still layer was built (for tests and benchmarks)
        self._build_moving()

    # --------------------------------------------------------------------------- building
    def _build_moving(self) -> None:
        key = tuple(self._keys[i] for i in self.moving)
        if key not in _MOVING_SCENES:
            offsets = _apart(len(self.moving))
            shifts = []
            for o in offsets:
                T = np.eye(4)
                T[:3, 3] = o
                shifts.append(T)
            scene = _scene([self.parts[i] for i in self.moving], shifts) if self.moving else None
            while len(_MOVING_SCENES) >= CACHED_SCENES:
                _MOVING_SCENES.pop(next(iter(_MOVING_SCENES)))
            _MOVING_SCENES[key] = (scene, offsets)  # type: ignore[assignment]
        self._moving_scene, self._offsets = _MOVING_SCENES[key]

    def poses(self) -> list[np.ndarray]:
        """T_world_link (4, 4) of every part, as PyBullet holds them now."""
        c = self.client
        frames: dict[tuple[int, int], np.ndarray] = {}
        per_body: dict[int, list[int]] = {}
        for body, link in self._ids:
            if link >= 0:
                per_body.setdefault(body, []).append(link)
        for body, links in per_body.items():
            states = pb.getLinkStates(body, links, computeForwardKinematics=True, physicsClientId=c)
            for link, state in zip(links, states, strict=True):
                frames[(body, link)] = pose_matrix(state[4], state[5])
        for body in {b for b, link in self._ids if link < 0}:
            position, xyzw = pb.getBasePositionAndOrientation(body, physicsClientId=c)
            frames[(body, -1)] = pose_matrix(position, xyzw) @ self._com_link[body]
        return [frames[i] for i in self._ids]

    def _update_still(self, poses: list[np.ndarray]) -> None:
        """Moves parts whose pose changed out of the still layer, and rebuilds it if any did."""
        if self._still_poses is not None:
            moved = [i for i, T in self._still_poses.items() if np.abs(poses[i] - T).max() > STILL]
            if not moved:
                return
            self.moving = sorted({*self.moving, *moved})
            self._build_moving()
        moving = set(self.moving)
        still = [i for i in range(len(self.parts)) if i not in moving]
        self._still_scene = _scene([self.parts[i] for i in still], [poses[i] for i in still])
        self._still_poses = {i: poses[i].copy() for i in still}
        self._still_parts = np.array(still, dtype=np.int32)
        self._still_hits = {}
        self.still_builds += 1

    # --------------------------------------------------------------------------- casting
    def _colour(
        self,
        part: np.ndarray,
        face: np.ndarray,
        normals: np.ndarray,
        light: np.ndarray = LIGHT_DIRECTION,
        up: np.ndarray = WORLD_Z,
    ) -> np.ndarray:
        """Shaded colours (N, 3) uint8 of triangle `face` of part `part`, per hit."""
        return _shade(self._face_rgb[self._face_offset[part] + face], normals, light, up)

    def _round_normals(
        self,
        part: np.ndarray,
        face: np.ndarray,
        normals: np.ndarray,
        rays: np.ndarray,
        t: np.ndarray,
        poses: dict[int, np.ndarray] | None,
    ) -> np.ndarray:
        """`normals` (N, 3) with those of round shapes' triangles replaced, as TinyRenderer
        has them, by the direction from the shape's centre to the hit, origin + t direction of
        `rays` (N, 6). Rays and normals are in the world if `poses` (of the parts) are given,
        else in each part's own frame."""
        centre = self._face_centre[self._face_offset[part] + face]
        round_ = np.flatnonzero(~np.isnan(centre[:, 0]))
        if not len(round_):
            return normals
        normals = np.array(normals)
        centre = centre[round_].astype(np.float64)
        if poses is not None:
            for index in np.unique(part[round_]):
                mine = part[round_] == index
                T = poses[index]
                centre[mine] = centre[mine] @ T[:3, :3].T + T[:3, 3]
        out = rays[round_, :3] + t[round_, None] * rays[round_, 3:] - centre
        normals[round_] = out / np.maximum(np.linalg.norm(out, axis=1, keepdims=True), 1e-12)
        return normals

    def _hits(self, camera: Camera, t, part, rgb) -> _Hits:
        seen = part >= 0
        return _Hits(
            t,
            rgb,
            np.where(seen, t + np.float32(camera.near), np.float32(camera.far)).astype(np.float32),
            np.where(seen, self.bodies[part], -1).astype(np.int32),
            np.where(seen, self.links[part], -1).astype(np.int32),
        )

    def _cast_still(self, camera: Camera, rays: _Rays) -> _Hits:
        """The still layer's hits for a camera, cast once per build of the layer."""
        if camera not in self._still_hits:
            n = len(rays.origins)
            t = np.full(n, np.inf, np.float32)
            part = np.full(n, -1, np.int32)
            rgb = np.full((n, 3), BACKGROUND_RGB, np.uint8)
            if len(self._still_parts):
                result = self._still_scene.cast_rays(  # type: ignore[union-attr]
                    o3d.core.Tensor.from_numpy(np.hstack([rays.origins, rays.directions])),
                    CAST_THREADS,
                )
                geometry, hit_t = result["geometry_ids"].numpy(), result["t_hit"].numpy()
                seen = (geometry != MISS) & (hit_t < camera.far - camera.near)
                t[seen] = hit_t[seen]
                part[seen] = self._still_parts[geometry[seen].astype(np.int64)]
                faces = result["primitive_ids"].numpy()[seen].astype(np.int64)
                cast = np.hstack([rays.origins, rays.directions])[seen]
                normals = _facing(result["primitive_normals"].numpy()[seen], cast[:, 3:])
                poses = self._still_poses
                normals = self._round_normals(part[seen], faces, normals, cast, t[seen], poses)
                rgb[seen] = self._colour(part[seen], faces, normals)
            self._still_hits[camera] = self._hits(camera, t, part, rgb)
        return self._still_hits[camera]

    def _camera_set(self, cameras: tuple[Camera, ...]) -> _CameraSet:
        """The cameras' rays, concatenated: pixel i of camera c is ray starts[c] + i."""
        if cameras not in self._sets:
            if len(self._sets) > 8:
                self._sets.clear()
            rays = [camera_rays(c) for c in cameras]
            counts = [len(r.origins) for r in rays]
            self._sets[cameras] = _CameraSet(
                rays,
                np.concatenate([[0], np.cumsum(counts)]).astype(np.int64),
                np.concatenate([r.origins for r in rays]),
                np.concatenate([r.directions for r in rays]),
                np.concatenate(
                    [
                        np.full(n, c.far - c.near, np.float32)
                        for c, n in zip(cameras, counts, strict=True)
                    ]
                ),
            )
        return self._sets[cameras]

    def _pixels(
        self, cameras: tuple[Camera, ...], rays: _CameraSet, poses, members: list[int]
    ) -> list[np.ndarray]:
        """Per moving part self.moving[k], k in `members`, the rays (of all cameras) that may
        meet it: those through the rectangle its bounding box projects to in each camera."""
        T_world_link = np.stack([poses[self.moving[k]] for k in members])  # (P, 4, 4)
        corners = np.stack([self.parts[self.moving[k]].corners for k in members])  # (P, 8, 3)
        corners = (
            corners @ T_world_link[:, :3, :3].transpose(0, 2, 1) + T_world_link[:, None, :3, 3]
        )
        found: list[list[np.ndarray]] = [[] for _ in members]
        for c, (camera, r) in enumerate(zip(cameras, rays.rays, strict=True)):
            w, h = camera.width, camera.height
            p = corners @ r.T_camera_world[:3, :3].T + r.T_camera_world[:3, 3]  # (P, 8, 3)
            z = p[..., 2]
            with np.errstate(divide="ignore", invalid="ignore"):
                uv = p[..., :2] / z[..., None] * np.diag(r.K)[:2] + r.K[:2, 2]
            # Pixel centres sit at integers; the box's image is the hull of its corners' images.
            low = np.maximum(np.ceil(uv.min(axis=1) - EDGE), 0).astype(int)
            high = np.minimum(np.floor(uv.max(axis=1) + EDGE) + 1, (w, h)).astype(int)
            straddles = z.min(axis=1) <= camera.near  # any pixel may see the part
            low[straddles], high[straddles] = (0, 0), (w, h)
            seen = (z.max(axis=1) > camera.near) & np.all(low < high, axis=1)
            for k in np.flatnonzero(seen):
                (u0, v0), (u1, v1) = low[k], high[k]
                rows = np.arange(v0, v1)[:, None] * w + rays.starts[c]
                found[k].append((rows + np.arange(u0, u1)).ravel())
        return [np.concatenate(f) if f else np.zeros(0, np.int64) for f in found]

    def _check_spacing(self, cameras: tuple[Camera, ...], poses: list[np.ndarray]) -> None:
        """A ray moved into one part's place meets another part no nearer than SPACING less its
        origin's distance from the part, the largest part's radius: beyond the camera's range."""
        radius = max(self.parts[i].radius for i in self.moving)
        for camera in cameras:
            r = camera_rays(camera)
            eye = r.T_world_camera[:3, 3]
            farthest = max(float(np.linalg.norm(eye - poses[i][:3, 3])) for i in self.moving)
            if farthest + r.reach + radius + camera.far >= SPACING:
                raise ValueError(
                    f"camera {camera.name!r}: parts {farthest:.1f} m away and a {camera.far} m "
                    f"range exceed the ray caster's {SPACING} m spacing"
                )

    def _local_rays(
        self, rays: _CameraSet, poses, members: list[int], pixel_sets: list[np.ndarray]
    ) -> np.ndarray:
        """(N, 6) float32: the rays `pixel_sets` (one set per member k) moved into the shifted
        frame of moving part self.moving[k], member after member."""
        local = np.empty((sum(len(p) for p in pixel_sets), 6), np.float32)
        at = 0
        for k, pixels in zip(members, pixel_sets, strict=True):
            if not len(pixels):
                continue
            T = poses[self.moving[k]]
            R = T[:3, :3]
            directions = np.take(rays.directions, pixels, axis=0) @ R.astype(np.float32)
            origins = np.empty_like(directions)  # contiguous: strided columns were slower
            # A ray starts at eye + near d: in the part's shifted frame, the eye's image there
            # plus near times the direction just rotated, camera by camera (pixels are sorted).
            bounds = np.searchsorted(pixels, rays.starts)
            for c, r in enumerate(rays.rays):
                lo, hi = bounds[c], bounds[c + 1]
                if lo < hi:
                    eye = (r.T_world_camera[:3, 3] - T[:3, 3]) @ R + self._offsets[k]
                    np.multiply(directions[lo:hi], np.float32(r.near), out=origins[lo:hi])
                    origins[lo:hi] += eye.astype(np.float32)
            end = at + len(pixels)
            local[at:end, :3], local[at:end, 3:] = origins, directions
            at = end
        return local

    def _cast_moving(
        self,
        cameras: tuple[Camera, ...],
        rays: _CameraSet,
        poses,
        t: np.ndarray,
        members: list[int],
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The hits of the moving parts self.moving[k], k in `members`, nearer than `t` (all
        cameras' rays, concatenated): rays, t and part index of each, and their colours. Every
        camera's rays go in one cast."""
        nothing = (np.zeros(0, np.int64), np.zeros(0, np.float32), np.zeros(0, np.int32), None)
        if self._moving_scene is None or not members:
            return nothing  # type: ignore[return-value]
        pixel_sets = self._pixels(cameras, rays, poses, members)
        counts = [len(p) for p in pixel_sets]
        if sum(counts) == 0:
            return nothing  # type: ignore[return-value]
        local = self._local_rays(rays, poses, members, pixel_sets)
        pixels = np.concatenate(pixel_sets)
        owner = np.repeat(np.asarray(members), counts)
        result = self._moving_scene.cast_rays(o3d.core.Tensor.from_numpy(local), CAST_THREADS)
        hit_t = result["t_hit"].numpy()
        keep = (result["geometry_ids"].numpy() == owner) & (hit_t < rays.limits[pixels])
        keep &= hit_t < t[pixels]
        index = np.flatnonzero(keep)
        if not len(index):
            return nothing  # type: ignore[return-value]
        # Where parts overlap on a pixel the nearest wins; a tie, the first part.
        index = _nearest_per_pixel(pixels[index], hit_t[index], index)
        owner = owner[index]
        # Shaded in each part's frame: the light and world z moved there, not every normal out.
        rotations = np.stack([poses[i][:3, :3] for i in self.moving]).astype(np.float32)
        light, up = (LIGHT_DIRECTION.astype(np.float32) @ rotations)[owner], rotations[owner, 2]
        part = np.asarray(self.moving, dtype=np.int32)[owner]
        faces = result["primitive_ids"].numpy()[index].astype(np.int64)
        cast = local[index]
        cast[:, :3] -= self._offsets[owner]  # from the part's shifted place to its own frame
        normals = _facing(result["primitive_normals"].numpy()[index], cast[:, 3:])
        normals = self._round_normals(part, faces, normals, cast, hit_t[index], None)
        rgb = self._colour(part, faces, normals, light, up)
        return pixels[index], hit_t[index], part, rgb

    def _occluded(
        self,
        rays: _CameraSet,
        poses,
        t: np.ndarray,
        members: list[int],
        pixel_sets: list[np.ndarray],
        where: np.ndarray | None,
    ) -> np.ndarray:
        """The rays (all cameras', concatenated; sorted, distinct) on which some moving part
        self.moving[k], k in `members` (whose rays are `pixel_sets`, from _pixels), lies
        nearer than `t` and the camera's range, among the rays `where` (bool, all rays; None:
        every ray): an any-hit test, neither the nearest part nor its colour. Each ray's own
        bound is its direction's length: the direction times the bound, and a bound of 1."""
        assert self._moving_scene is not None and members
        pixels = np.concatenate(pixel_sets)
        bound = np.minimum(t[pixels], rays.limits[pixels])
        live = bound > 0.0  # nothing lies nearer than a hit at the near plane
        if where is not None:
            live &= where[pixels]
        if not live.all():
            ends = np.cumsum([len(p) for p in pixel_sets])
            pixel_sets = [p[live[e - len(p) : e]] for p, e in zip(pixel_sets, ends, strict=True)]
            pixels, bound = pixels[live], bound[live]
        if not len(pixels):
            return pixels
        local = self._local_rays(rays, poses, members, pixel_sets)
        local[:, 3:] *= bound[:, None]
        hit = self._moving_scene.test_occlusions(
            o3d.core.Tensor.from_numpy(local), 0.0, 1.0, CAST_THREADS
        ).numpy()
        occluded = np.zeros(int(rays.starts[-1]), dtype=bool)
        occluded[pixels[hit]] = True
        return np.flatnonzero(occluded)

    # --------------------------------------------------------------------------- render
    def render_cameras(
        self,
        cameras: list[Camera] | tuple[Camera, ...],
        poses: list[np.ndarray] | None = None,
        robot_mask: bool = False,
        robot_where: RobotWhere | None = None,
    ) -> list[RGBDFrame]:
        """The cameras' frames from one reading of the poses (or the `poses()` given).

        robot_mask: the robot's moving links are cast for their mask only (any hit before
        what else the pixel sees): their pixels get the robot's body id, link ROBOT_MASK_LINK,
        depth `far` (not valid) and black, and every other pixel is as without it. For what
        takes the robot out (perception), at a fraction of the cost of shading it.

        robot_where (with robot_mask): called per camera with the frame as it is without the
        robot's moving links and the pixels (row-major, sorted) that they may cover; it returns
        which of them (bool) to look for the robot at. The others show what lies behind the
        robot: for a reader to whom those pixels are the same whether the robot hides them.
        """
        cameras = tuple(cameras)
        with self._lock:
            poses = self.poses() if poses is None else poses
            self._update_still(poses)
            rays = self._camera_set(cameras)
            still = [self._cast_still(c, r) for c, r in zip(cameras, rays.rays, strict=True)]
            t = np.concatenate([s.t for s in still])
            if self._moving_scene is not None:
                self._check_spacing(cameras, poses)
            robot = [k for k, i in enumerate(self.moving) if self.bodies[i] == self.robot]
            shaded = [k for k in range(len(self.moving)) if not robot_mask or k not in robot]
            pixels, hit_t, part, rgb = self._cast_moving(cameras, rays, poses, t, shaded)
            images = []
            for c, (camera, s) in enumerate(zip(cameras, still, strict=True)):
                image = {k: getattr(s, k).copy() for k in ("rgb", "depth", "body", "link")}
                mine = (pixels >= rays.starts[c]) & (pixels < rays.starts[c + 1])
                at = pixels[mine] - rays.starts[c]
                if len(at):
                    image["rgb"][at] = rgb[mine]
                    image["depth"][at] = hit_t[mine] + np.float32(camera.near)
                    image["body"][at] = self.bodies[part[mine]]
                    image["link"][at] = self.links[part[mine]]
                images.append(image)
            if robot_mask and robot and self._moving_scene is not None:
                nearest = t.copy()
                nearest[pixels] = hit_t
                pixel_sets = self._pixels(cameras, rays, poses, robot)
                where = None
                if robot_where is not None:
                    where = self._robot_where(cameras, rays, images, pixel_sets, robot_where)
                masked = self._occluded(rays, poses, nearest, robot, pixel_sets, where)
                for c, (camera, image) in enumerate(zip(cameras, images, strict=True)):
                    lo, hi = np.searchsorted(masked, rays.starts[c : c + 2])
                    at = masked[lo:hi] - rays.starts[c]
                    image["rgb"][at] = 0
                    image["depth"][at] = np.float32(camera.far)
                    image["body"][at] = self.robot
                    image["link"][at] = ROBOT_MASK_LINK
        return [
            self._frame(camera, r, image)
            for camera, r, image in zip(cameras, rays.rays, images, strict=True)
        ]

    @staticmethod
    def _frame(camera: Camera, r: _Rays, image: dict[str, np.ndarray]) -> RGBDFrame:
        h, w = camera.height, camera.width
        return RGBDFrame(
            name=camera.name,
            rgb=image["rgb"].reshape(h, w, 3),
            depth=image["depth"].reshape(h, w),
            body_id=image["body"].reshape(h, w),
            link_index=image["link"].reshape(h, w),
            K=r.K.copy(),
            T_world_camera=r.T_world_camera.copy(),
            near=camera.near,
            far=camera.far,
        )

    def _robot_where(
        self,
        cameras: tuple[Camera, ...],
        rays: _CameraSet,
        images: list[dict[str, np.ndarray]],
        pixel_sets: list[np.ndarray],
        robot_where: RobotWhere,
    ) -> np.ndarray:
        """(all rays,) bool: where robot_where wants the robot looked for."""
        covered = np.zeros(int(rays.starts[-1]), dtype=bool)
        for p in pixel_sets:
            covered[p] = True
        where = np.zeros_like(covered)
        for c, (camera, r, image) in enumerate(zip(cameras, rays.rays, images, strict=True)):
            lo, hi = rays.starts[c], rays.starts[c + 1]
            flat = np.flatnonzero(covered[lo:hi])
            if len(flat):
                # views, not copies: the frame is read before the robot's pixels are marked
                wanted = robot_where(self._frame(camera, r, image), flat)
                where[lo + flat[np.asarray(wanted, dtype=bool)]] = True
        return where

    def render(self, camera: Camera) -> RGBDFrame:
        """One camera's frame."""
        return self.render_cameras([camera])[0]


def _signature(world: World) -> tuple[int, ...]:
    c = world.client
    count = pb.getNumBodies(physicsClientId=c)
    return (c, *(pb.getBodyUniqueId(i, physicsClientId=c) for i in range(count)))


_RAYCASTERS: weakref.WeakKeyDictionary[World, Raycaster] = weakref.WeakKeyDictionary()


def raycaster(world: World) -> Raycaster:
    """The world's Raycaster, built on first use, again when bodies were added or removed."""
    cached = _RAYCASTERS.get(world)
    if cached is None or cached.signature != _signature(world):
        cached = Raycaster(world)
        _RAYCASTERS[world] = cached
    return cached
