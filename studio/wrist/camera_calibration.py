"""A camera's intrinsics from a video of a printed checkerboard (cv2.calibrateCamera).

Film the board flat on a table or a wall from many sides: tilted, near and far, in every part of
the image. Frames are taken evenly through the video; those where the whole board is found
(cv2.findChessboardCorners, refined with cv2.cornerSubPix) are the views.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import cv2
import numpy as np

from studio.wrist.video import video_frames

MOST_VIEWS = 40  # views handed to the calibration (more adds time, little accuracy)
LEAST_VIEWS = 5


@dataclass(frozen=True)
class Calibration:
    width: int
    height: int
    camera_matrix: np.ndarray  # (3, 3)
    distortion: np.ndarray  # (5,) k1, k2, p1, p2, k3
    reprojection_px: float  # RMS reprojection error over the views
    views: int  # frames in which the board was found and used
    frames: int  # frames read


def calibrate(
    video: str | os.PathLike[str],
    board: tuple[int, int] = (9, 6),
    square: float = 0.025,
    most_views: int = MOST_VIEWS,
) -> Calibration:
    """The camera that filmed `video`, from a checkerboard of `board` inner corners (columns,
    rows) and squares `square` metres wide. Raises ValueError naming the video when fewer than
    LEAST_VIEWS frames show the whole board."""
    if board[0] < 2 or board[1] < 2:
        raise ValueError(f"the board needs at least 2x2 inner corners, got {board[0]}x{board[1]}")
    if not (np.isfinite(square) and square > 0):
        raise ValueError(f"the square size must be a length > 0 (metres), got {square}")
    capture = cv2.VideoCapture(str(video))
    count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) if capture.isOpened() else 0
    capture.release()
    stride = max(1, count // (3 * most_views)) if count > 0 else 1
    _, frames = video_frames(video)
    grid = np.zeros((board[0] * board[1], 3), np.float32)
    grid[:, :2] = np.mgrid[0 : board[0], 0 : board[1]].T.reshape(-1, 2) * square
    found: list[np.ndarray] = []
    size: tuple[int, int] | None = None
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    read = 0
    for read, image in enumerate(frames, start=1):
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        size = (gray.shape[1], gray.shape[0])
        if (read - 1) % stride:
            continue
        ok, corners = cv2.findChessboardCorners(
            gray, board, flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
        )
        if ok:
            found.append(cv2.cornerSubPix(gray, corners, (11, 11), (-1, -1), criteria))
    if size is None:
        raise ValueError(f"{video}: not a video OpenCV can read (no frame decodes)")
    if len(found) < LEAST_VIEWS:
        raise ValueError(
            f"{video}: a {board[0]}x{board[1]} checkerboard (inner corners) is whole in "
            f"{len(found)} of the frames tried; calibration needs at least {LEAST_VIEWS}"
        )
    pick = np.linspace(0, len(found) - 1, min(most_views, len(found))).round().astype(int)
    views = [found[i] for i in pick]
    rms, K, distortion, _, _ = cv2.calibrateCamera(
        [grid] * len(views),
        views,
        size,
        np.eye(3),
        np.zeros(5),  # type: ignore[arg-type]
    )
    return Calibration(
        size[0], size[1], K, np.asarray(distortion).ravel()[:5], float(rms), len(views), read
    )


__all__ = ["Calibration", "calibrate"]
