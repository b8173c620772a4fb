"""A wrist path from a video of an ArUco marker worn on the back of the wrist (OpenCV).

In each frame cv2.aruco finds the marker (sub-pixel corners); cv2.solvePnP (IPPE_SQUARE, made
for a square's four corners) gives its pose in the camera, and the camera file's world_from_camera
takes it to the world. The wrist point is the marker's centre plus `offset`, in the marker's own
frame (x right and y up in the printed marker, z out of its face). Frames without the marker are
dropped and listed, as are detections that would need the hand to move faster than `max_speed`
(a wrong detection, or a pose flipped by the square's two-fold ambiguity). Timestamps come from
the video's frame rate, 0 at the first kept frame; orientations (w, x, y, z) are the marker's.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from studio.wrist.path import WristPath, smooth
from studio.wrist.video_camera import VideoCamera

DICTIONARIES: tuple[str, ...] = tuple(
    sorted(name for name in dir(cv2.aruco) if name.startswith("DICT_") and name.upper() == name)
)
MAX_HAND_SPEED = 3.0  # m/s: a hand's quick reach stays under this; faster is a wrong pose
CONSISTENCY_WINDOW = 5  # detections either side that pick a trustworthy first point


@dataclass(frozen=True)
class Marker:
    """The marker worn on the wrist: its printed black square's edge (metres), id, dictionary,
    and the wrist point's offset from its centre in the marker's frame (metres)."""

    size: float
    id: int = 0
    dictionary: str = "DICT_4X4_50"
    offset: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        if not (np.isfinite(self.size) and self.size > 0):
            raise ValueError(f"the marker size must be a length > 0 (metres), got {self.size}")
        if self.dictionary not in DICTIONARIES:
            raise ValueError(
                f"the marker dictionary must be one of {{{', '.join(DICTIONARIES)}}}, "
                f"got {self.dictionary!r}"
            )
        if not np.all(np.isfinite(self.offset)) or len(self.offset) != 3:
            raise ValueError(f"the offset must be three finite numbers, got {self.offset}")

    def corners(self) -> np.ndarray:
        """(4, 3) corners in the marker's frame, in the order cv2.aruco reports them."""
        h = self.size / 2
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])


@dataclass(frozen=True)
class VideoTrack:
    """What a video gave: the path, and the frames that are not in it."""

    path: WristPath
    frames: int  # frames read from the video
    fps: float
    kept: tuple[int, ...]  # the frame index of each path point
    lost: tuple[int, ...]  # frames where the marker was not found
    rejected: tuple[int, ...]  # frames whose pose jumped faster than a hand moves

    def summary(self) -> str:
        """One line: how many frames gave the path and which did not."""
        said = f"{len(self.kept)} of {self.frames} frames kept"
        if self.lost:
            said += f"; marker lost in {len(self.lost)} ({frame_ranges(self.lost)})"
        if self.rejected:
            said += f"; {len(self.rejected)} rejected as jumps ({frame_ranges(self.rejected)})"
        return said


def frame_ranges(frames: tuple[int, ...] | list[int], most: int = 8) -> str:
    """Frame indices as ranges: "3-7, 12, 40-41" (the first `most` ranges, then "...")."""
    runs: list[list[int]] = []
    for f in sorted(frames):
        if runs and f == runs[-1][1] + 1:
            runs[-1][1] = f
        else:
            runs.append([f, f])
    said = [f"{a}-{b}" if b > a else f"{a}" for a, b in runs[:most]]
    return ", ".join(said) + (", ..." if len(runs) > most else "")


def video_frames(video: str | os.PathLike[str]) -> tuple[float, Iterator[np.ndarray]]:
    """(the frame rate, the frames as BGR images); a ValueError naming the file if OpenCV cannot
    read it as a video or it gives no frame rate."""
    source = str(video)
    if not Path(video).is_file():
        raise FileNotFoundError(f"{source}: no such video file")
    capture = cv2.VideoCapture(source)
    if not capture.isOpened():
        capture.release()
        raise ValueError(f"{source}: not a video OpenCV can read (corrupt, or an unknown codec)")
    fps = float(capture.get(cv2.CAP_PROP_FPS))
    if not (np.isfinite(fps) and fps > 0):
        capture.release()
        raise ValueError(f"{source}: the video gives no frame rate (got {fps})")

    def frames() -> Iterator[np.ndarray]:
        try:
            while True:
                ok, image = capture.read()
                if not ok:
                    return
                yield image
        finally:
            capture.release()

    return fps, frames()


def _detector(dictionary: str) -> cv2.aruco.ArucoDetector:
    parameters = cv2.aruco.DetectorParameters()
    parameters.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_SUBPIX
    return cv2.aruco.ArucoDetector(
        cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, dictionary)), parameters
    )


@dataclass(frozen=True)
class _Detections:
    frames: int
    fps: float
    index: list[int]  # frames with the marker
    p_world: list[np.ndarray]  # (3,) the wrist point
    R_world_marker: list[np.ndarray]  # (3, 3)
    other_ids: set[int]  # markers seen that are not ours (for the error that finds none)


def _detect(video: str | os.PathLike[str], camera: VideoCamera, marker: Marker) -> _Detections:
    fps, frames = video_frames(video)
    detector = _detector(marker.dictionary)
    corners_marker = marker.corners()
    R_wc, t_wc = camera.T_world_camera[:3, :3], camera.T_world_camera[:3, 3]
    index: list[int] = []
    points: list[np.ndarray] = []
    turns: list[np.ndarray] = []
    others: set[int] = set()
    count = 0
    for count, image in enumerate(frames, start=1):
        if count == 1 and image.shape[:2] != (camera.height, camera.width):
            raise ValueError(
                f"{video}: frames are {image.shape[1]}x{image.shape[0]} pixels but "
                f"{camera.source} describes a {camera.width}x{camera.height} camera"
            )
        gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
        found, ids, _ = detector.detectMarkers(gray)
        if ids is None:
            continue
        ids = [int(i) for i in ids.ravel()]
        others.update(i for i in ids if i != marker.id)
        if marker.id not in ids:
            continue
        corners_px = np.asarray(found[ids.index(marker.id)], dtype=np.float64).reshape(4, 2)
        ok, rvec, tvec = cv2.solvePnP(
            corners_marker,
            corners_px,
            camera.camera_matrix,
            camera.distortion,
            flags=cv2.SOLVEPNP_IPPE_SQUARE,
        )
        if not ok:
            continue
        R_cm = cv2.Rodrigues(rvec)[0]
        p_camera = R_cm @ np.asarray(marker.offset) + tvec.ravel()
        index.append(count - 1)
        points.append(R_wc @ p_camera + t_wc)
        turns.append(R_wc @ R_cm)
    if count == 0:
        raise ValueError(f"{video}: not a video OpenCV can read (no frame decodes)")
    return _Detections(count, fps, index, points, turns, others)


def reject_jumps(times: np.ndarray, points: np.ndarray, max_speed: float) -> np.ndarray:
    """A mask (N,) of the points kept: from the point most consistent with its neighbours, each
    next point (forwards and backwards) is kept if reaching it from the last kept one needs no
    more than `max_speed` (m/s). `times` (N,) increasing, `points` (N, 3)."""
    n = len(points)
    keep = np.zeros(n, dtype=bool)
    if n == 0:
        return keep

    def speed(i: int, j: int) -> float:
        return float(np.linalg.norm(points[j] - points[i]) / abs(times[j] - times[i]))

    def spread(i: int) -> float:
        near = [j for j in range(i - CONSISTENCY_WINDOW, i + CONSISTENCY_WINDOW + 1) if j != i]
        speeds = [speed(i, j) for j in near if 0 <= j < n]
        return float(np.median(speeds)) if speeds else 0.0

    start = min(range(n), key=spread)
    keep[start] = True
    for direction in (1, -1):
        last = start
        for j in range(start + direction, n if direction == 1 else -1, direction):
            if speed(last, j) <= max_speed:
                keep[j] = True
                last = j
    return keep


def recover(
    video: str | os.PathLike[str],
    camera: VideoCamera,
    marker: Marker,
    max_speed: float = MAX_HAND_SPEED,
    smooth_window: int = 0,
    scene: str | None = None,
    anchor: tuple[str, tuple[float, float, float]] | None = None,
) -> VideoTrack:
    """The wrist path the video shows, in the world frame (metres, seconds, wxyz).

    Args:
        video: a file OpenCV reads (mp4, mov, avi, ...).
        camera: the camera that filmed it (studio.wrist.video_camera).
        marker: the marker worn on the wrist.
        max_speed: m/s; a detection that would need a faster hand is rejected.
        smooth_window: a centred moving average over this many points (0 or 1: none).
        scene: the scene name the path is written with.
        anchor: (object, its position when filmed): the path moves with that object.
    Raises ValueError (naming the video) when it cannot be read, the marker is never seen, or
    fewer than two frames are kept."""
    if not (np.isfinite(max_speed) and max_speed > 0):
        raise ValueError(f"the maximum speed must be > 0 (m/s), got {max_speed}")
    if smooth_window < 0:
        raise ValueError(f"the smoothing window must be >= 0 points, got {smooth_window}")
    seen = _detect(video, camera, marker)
    found = set(seen.index)
    lost = tuple(i for i in range(seen.frames) if i not in found)
    if not seen.index:
        also = f"; it shows id {sorted(seen.other_ids)}" if seen.other_ids else ""
        raise ValueError(
            f"{video}: marker id {marker.id} ({marker.dictionary}) is in none of its "
            f"{seen.frames} frames{also}"
        )
    times = np.asarray(seen.index, dtype=np.float64) / seen.fps
    points = np.asarray(seen.p_world)
    keep = reject_jumps(times, points, max_speed)
    rejected = tuple(i for i, k in zip(seen.index, keep, strict=True) if not k)
    kept = tuple(i for i, k in zip(seen.index, keep, strict=True) if k)
    if len(kept) < 2:
        raise ValueError(
            f"{video}: the marker gives {len(kept)} usable frame(s) of {seen.frames}; a wrist "
            "path needs at least 2"
        )
    points, times = points[keep], times[keep]
    if smooth_window > 1:
        points = smooth(points, smooth_window)
    xyzw = Rotation.from_matrix(np.asarray(seen.R_world_marker)[keep]).as_quat()
    path = WristPath(
        positions=points,
        timestamps=times - times[0],
        orientations=xyzw[:, [3, 0, 1, 2]],  # scipy's x, y, z, w to the studio's w, x, y, z
        scene=scene,
        anchor=None if anchor is None else anchor[0],
        anchor_position=None if anchor is None else anchor[1],
    )
    return VideoTrack(path, seen.frames, seen.fps, kept, lost, rejected)


__all__ = ["DICTIONARIES", "MAX_HAND_SPEED", "Marker", "VideoTrack", "recover", "video_frames"]
