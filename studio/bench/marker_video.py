"""Videos of an ArUco marker moved along a known path, seen by a known camera (cv2 only).

The marker image (cv2.aruco.generateImageMarker, inside a white margin as printed) is warped
into each frame by the homography that the camera's projection of its corners gives, so a frame
is what a pinhole camera without distortion sees of a flat printed marker. Used by the tests and
by `omniguide bench wrist-video` to check a recovered path against the path it was made from.
"""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from studio.wrist.video_camera import VideoCamera

MARGIN = 0.25  # the white margin around the printed black square, as a fraction of its edge
PIXELS = 400  # the marker image's edge before warping
BACKGROUND = 150  # grey level behind the marker


def look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray | None = None) -> np.ndarray:
    """T_world_camera (4, 4) in OpenCV's axes (x right, y down, z forward) for a camera at `eye`
    looking at `target` with the world's z up (or `up`) above the image's centre."""
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    z = np.asarray(target, dtype=np.float64) - np.asarray(eye, dtype=np.float64)
    z /= np.linalg.norm(z)
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, y, z], axis=1)
    T[:3, 3] = eye
    return T


def camera(
    eye: np.ndarray, target: np.ndarray, width: int = 1280, height: int = 720, fx: float = 900.0
) -> VideoCamera:
    """A pinhole camera without distortion, the principal point at the image's centre."""
    K = np.array([[fx, 0.0, (width - 1) / 2], [0.0, fx, (height - 1) / 2], [0.0, 0.0, 1.0]])
    return VideoCamera(width, height, K, np.zeros(5), look_at(eye, target))


def camera_json(cam: VideoCamera) -> dict:
    """The camera as a camera file's JSON (studio.wrist.video_camera)."""
    K = cam.camera_matrix
    return {
        "width": cam.width,
        "height": cam.height,
        "intrinsics": {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2]},
        "distortion": cam.distortion.tolist(),
        "world_from_camera": cam.T_world_camera.tolist(),
    }


def facing(cam: VideoCamera, points: np.ndarray, wobble_deg: float = 15.0) -> np.ndarray:
    """(N, 3, 3) marker rotations in the world: each face turned to the camera, then rocked by up
    to `wobble_deg` about its x and y axes along the path (a wrist turns as it moves)."""
    eye = cam.T_world_camera[:3, 3]
    camera_down = cam.T_world_camera[:3, 1]
    n = len(points)
    phase = np.linspace(0.0, 2 * np.pi, n)
    rotations = []
    for i, p in enumerate(points):
        z = eye - p
        z /= np.linalg.norm(z)
        y = -camera_down + np.dot(camera_down, z) * z  # the marker's up: the image's up
        y /= np.linalg.norm(y)
        x = np.cross(y, z)
        base = np.stack([x, y, z], axis=1)
        rock = Rotation.from_euler(
            "xy", [wobble_deg * np.sin(phase[i]), wobble_deg * np.sin(2 * phase[i])], degrees=True
        )
        rotations.append(base @ rock.as_matrix())
    return np.asarray(rotations)


def marker_image(marker_id: int = 0, dictionary: str = "DICT_4X4_50") -> np.ndarray:
    """The printed marker: the black square (PIXELS wide) inside its white margin, grey uint8."""
    aruco = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary))
    square = cv2.aruco.generateImageMarker(aruco, marker_id, PIXELS)
    pad = round(MARGIN * PIXELS)
    return cv2.copyMakeBorder(square, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def render(
    cam: VideoCamera,
    R_world_marker: np.ndarray,
    p_world_marker: np.ndarray,
    size: float,
    image: np.ndarray,
) -> np.ndarray:
    """One BGR frame: the marker `image` (from marker_image) with its black square `size` metres
    wide, centred at p_world_marker (3,) with rotation R_world_marker (3, 3)."""
    frame = np.full((cam.height, cam.width), BACKGROUND, dtype=np.uint8)
    edge = size * (1 + 2 * MARGIN)
    render_plane(cam, R_world_marker, p_world_marker, (edge, edge), image, frame)
    return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)


def render_plane(
    cam: VideoCamera,
    R_world_plane: np.ndarray,
    p_world_plane: np.ndarray,
    extent: tuple[float, float],
    image: np.ndarray,
    frame: np.ndarray,
) -> None:
    """Warps `image` (grey) into `frame` (grey, in place) as a flat print `extent` (width, height)
    metres, centred at p_world_plane with rotation R_world_plane: the image's top edge along
    the plane's +y side, its left edge at -x, its face toward +z."""
    w, h = extent[0] / 2, extent[1] / 2
    corners = np.array([[-w, h, 0.0], [w, h, 0.0], [w, -h, 0.0], [-w, -h, 0.0]])
    T_camera_world = np.linalg.inv(cam.T_world_camera)
    p_world = corners @ R_world_plane.T + p_world_plane
    p_camera = p_world @ T_camera_world[:3, :3].T + T_camera_world[:3, 3]
    pixels, _ = cv2.projectPoints(
        p_camera, np.zeros(3), np.zeros(3), cam.camera_matrix, cam.distortion
    )
    rows, columns = image.shape[:2]
    source = np.array(
        [[-0.5, -0.5], [columns - 0.5, -0.5], [columns - 0.5, rows - 0.5], [-0.5, rows - 0.5]],
        dtype=np.float32,
    )
    H = cv2.getPerspectiveTransform(source, pixels.reshape(4, 2).astype(np.float32))
    cv2.warpPerspective(
        image,
        H,
        (cam.width, cam.height),
        dst=frame,
        flags=cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_TRANSPARENT,
    )


def checkerboard_image(board: tuple[int, int], pixels_per_square: int = 60) -> np.ndarray:
    """A printed checkerboard with `board` (columns, rows) inner corners inside a white margin
    of one square, grey uint8."""
    columns, rows = board[0] + 1, board[1] + 1
    squares = (np.add.outer(np.arange(rows), np.arange(columns)) % 2) * 255
    image = np.kron(squares, np.ones((pixels_per_square, pixels_per_square))).astype(np.uint8)
    pad = pixels_per_square
    return cv2.copyMakeBorder(image, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=255)


def checkerboard_frame(
    cam: VideoCamera,
    R_world_board: np.ndarray,
    p_world_board: np.ndarray,
    board: tuple[int, int],
    square: float,
) -> np.ndarray:
    """One BGR frame of a checkerboard (`square` metres) centred at p_world_board."""
    image = checkerboard_image(board)
    extent = ((board[0] + 3) * square, (board[1] + 3) * square)
    frame = np.full((cam.height, cam.width), BACKGROUND, dtype=np.uint8)
    render_plane(cam, R_world_board, p_world_board, extent, image, frame)
    return cv2.cvtColor(frame, cv2.COLOR_GRAY2BGR)


def write_frames(path: str | os.PathLike[str], fps: float, frames: list[np.ndarray]) -> Path:
    """BGR `frames` (all one size) as an .mp4 (fourcc mp4v)."""
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (width, height))
    if not writer.isOpened():
        raise ValueError(f"{path}: cv2.VideoWriter cannot write an mp4v video here")
    try:
        for frame in frames:
            writer.write(frame)
    finally:
        writer.release()
    return Path(path)


def write_video(
    path: str | os.PathLike[str],
    cam: VideoCamera,
    fps: float,
    poses: list[tuple[np.ndarray, np.ndarray] | None],
    size: float,
    marker_id: int = 0,
    dictionary: str = "DICT_4X4_50",
) -> Path:
    """An .mp4 (fourcc mp4v) with one frame per entry of `poses`: (R_world_marker, p_world) or
    None for a frame without the marker."""
    image = marker_image(marker_id, dictionary)
    writer = cv2.VideoWriter(
        str(path), cv2.VideoWriter.fourcc(*"mp4v"), fps, (cam.width, cam.height)
    )
    if not writer.isOpened():
        raise ValueError(f"{path}: cv2.VideoWriter cannot write an mp4v video here")
    empty = np.full((cam.height, cam.width, 3), BACKGROUND, dtype=np.uint8)
    try:
        for pose in poses:
            writer.write(empty if pose is None else render(cam, pose[0], pose[1], size, image))
    finally:
        writer.release()
    return Path(path)
