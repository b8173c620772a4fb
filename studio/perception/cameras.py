"""Pinhole cameras for scene files: intrinsics, extrinsics, PyBullet matrices, the RGB-D frame
every renderer makes (studio.perception.rendering chooses one), and PyBullet's TinyRenderer.

Frames: the world has z up; a camera frame follows OpenCV (x right, y down, z forward along the
optical axis). Pixel centres sit at integer (u, v), u along a row, v down the rows, (0, 0) the
top-left pixel, so the principal point of a W x H image is ((W - 1) / 2, (H - 1) / 2).
PyBullet's matrices are OpenGL's (camera looks down -z, y up), flattened column-major.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pybullet as pb

from studio.sim.scene import Camera
from studio.sim.world import World

WORLD_UP = np.array([0.0, 0.0, 1.0])
FALLBACK_UP = np.array([1.0, 0.0, 0.0])  # for a camera looking straight up or down
BODY_BITS = 24  # PyBullet packs a mask value as body + ((link + 1) << 24)
T_OPENGL_OPENCV = np.diag([1.0, -1.0, -1.0, 1.0])  # flips y and z; its own inverse


@dataclass(frozen=True)
class RGBDFrame:
    """One rendered view: colour, metric depth along the optical axis, and body ids per pixel.

    rgb (H, W, 3) uint8; depth (H, W) float32 metres, `far` where nothing was hit;
    body_id (H, W) int32, -1 for background; link_index (H, W) int32, -1 for a body's base and
    for background (-2: a robot pixel cast for its mask only, render_all's robot_mask);
    K (3, 3); T_world_camera (4, 4) in the OpenCV camera convention.
    """

    name: str
    rgb: np.ndarray
    depth: np.ndarray
    body_id: np.ndarray
    link_index: np.ndarray
    K: np.ndarray
    T_world_camera: np.ndarray
    near: float
    far: float

    @property
    def valid(self) -> np.ndarray:
        """(H, W) bool: pixels whose depth hit something between the near and far planes."""
        return depth_valid(self.depth, self.far)


def depth_valid(depth: np.ndarray, far: float) -> np.ndarray:
    """Per depth (any shape): whether it hit something between the near and far planes."""
    return np.isfinite(depth) & (depth > 0.0) & (depth < np.float32(far))


def intrinsics(camera: Camera) -> np.ndarray:
    """K (3, 3) of a pinhole with square pixels, vertical fov and the principal point centred."""
    fy = camera.height / (2.0 * math.tan(math.radians(camera.fov_deg) / 2.0))
    return np.array(
        [
            [fy, 0.0, (camera.width - 1) / 2.0],
            [0.0, fy, (camera.height - 1) / 2.0],
            [0.0, 0.0, 1.0],
        ]
    )


def extrinsics(camera: Camera) -> np.ndarray:
    """T_world_camera (4, 4): the camera at `position` looking at `target`, world z up.

    A view direction parallel to world z takes world x as its up vector instead.
    """
    eye = np.asarray(camera.position, dtype=float)
    forward = np.asarray(camera.target, dtype=float) - eye
    norm = np.linalg.norm(forward)
    if not np.isfinite(norm) or norm < 1e-9:
        raise ValueError(f"camera {camera.name!r}: target must differ from position")
    forward /= norm
    up = WORLD_UP if abs(forward @ WORLD_UP) < 1.0 - 1e-6 else FALLBACK_UP
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    T = np.eye(4)
    T[:3, :3] = np.column_stack([right, down, forward])
    T[:3, 3] = eye
    return T


def view_matrix(camera: Camera) -> tuple[float, ...]:
    """PyBullet's view matrix (16, column-major): world to the OpenGL camera frame."""
    T_opengl_world = T_OPENGL_OPENCV @ np.linalg.inv(extrinsics(camera))
    return tuple(float(x) for x in T_opengl_world.flatten(order="F"))


def projection_matrix(camera: Camera) -> tuple[float, ...]:
    """PyBullet's projection matrix (16, column-major), the OpenGL frustum matching `intrinsics`.

    TinyRenderer samples pixel u at NDC x = 2u/W - 1 and row v at NDC y = 1 - 2(v + 1)/H (pixel
    corners, not centres), so the frustum is shifted by (1/W, 1/H) in NDC to put pixel centres on
    the rays of `intrinsics` (measured: back-projected table and box pixels then sit within 3 um
    of their true surfaces; unshifted they are off by up to 5 mm).
    """
    n, f = camera.near, camera.far
    fy = 1.0 / math.tan(math.radians(camera.fov_deg) / 2.0)
    P = np.zeros((4, 4))
    P[0, 0] = fy * camera.height / camera.width
    P[1, 1] = fy
    P[0, 2] = 1.0 / camera.width  # x_ndc -= 1/W
    P[1, 2] = 1.0 / camera.height  # y_ndc -= 1/H
    P[2, 2] = (f + n) / (n - f)
    P[2, 3] = 2.0 * f * n / (n - f)
    P[3, 2] = -1.0
    return tuple(float(x) for x in P.flatten(order="F"))


def metric_depth(buffer: np.ndarray, near: float, far: float) -> np.ndarray:
    """OpenGL depth buffer values in [0, 1] to metres along the optical axis (float32)."""
    d = np.asarray(buffer, dtype=np.float64)
    return (far * near / (far - (far - near) * d)).astype(np.float32)


def render_tiny(world: World, camera: Camera) -> RGBDFrame:
    """Renders one camera with PyBullet's TinyRenderer (CPU, deterministic)."""
    w, h = camera.width, camera.height
    _, _, rgba, buffer, mask = pb.getCameraImage(
        w,
        h,
        viewMatrix=view_matrix(camera),
        projectionMatrix=projection_matrix(camera),
        renderer=pb.ER_TINY_RENDERER,
        flags=pb.ER_SEGMENTATION_MASK_OBJECT_AND_LINKINDEX,
        physicsClientId=world.client,
    )
    rgb = np.asarray(rgba, dtype=np.uint8).reshape(h, w, 4)[:, :, :3].copy()
    mask = np.asarray(mask, dtype=np.int64).reshape(h, w)
    hit = mask >= 0
    body = np.where(hit, mask & ((1 << BODY_BITS) - 1), -1).astype(np.int32)
    link = np.where(hit, (mask >> BODY_BITS) - 1, -1).astype(np.int32)
    depth = metric_depth(np.asarray(buffer).reshape(h, w), camera.near, camera.far)
    return RGBDFrame(
        name=camera.name,
        rgb=rgb,
        depth=depth,
        body_id=body,
        link_index=link,
        K=intrinsics(camera),
        T_world_camera=extrinsics(camera),
        near=camera.near,
        far=camera.far,
    )


def project(K: np.ndarray, T_world_camera: np.ndarray, p_world: np.ndarray) -> np.ndarray:
    """World points (..., 3) to pixels (..., 2) as (u, v); points behind the camera give NaN."""
    p = np.asarray(p_world, dtype=float)
    T_camera_world = np.linalg.inv(T_world_camera)
    p_cam = p @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    z = p_cam[..., 2:3]
    uvw = p_cam @ np.asarray(K, dtype=float).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = np.where(z > 0, uvw[..., :2] / z, np.nan)
    return uv
