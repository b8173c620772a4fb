"""A video camera as a file: its image size, pinhole intrinsics, lens distortion and pose.

Format (JSON):
    {"width": 1280, "height": 720,
     "intrinsics": {"fx": 900.0, "fy": 900.0, "cx": 640.0, "cy": 360.0},
     "distortion": [k1, k2, p1, p2, k3],
     "world_from_camera": [[r, r, r, x], [r, r, r, y], [r, r, r, z], [0, 0, 0, 1]]}

Pixels and the distortion are OpenCV's (cv2.calibrateCamera's model). The camera's axes are
OpenCV's: x right, y down, z forward (out of the lens). `world_from_camera` maps a point in those
axes to the world frame (metres, z up), so `p_world = T[:3, :3] @ p_camera + T[:3, 3]`.

`omniguide wrist-path --calibrate` writes the intrinsics part (no world_from_camera); a camera
file read for a video needs the pose too, and says so when it is missing.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from annotated_types import Ge
from pydantic import Strict

from energies.files import write_atomically
from energies.validation import (
    ConfigError,
    FieldError,
    Form,
    Number,
    Positive,
    dump,
    read,
    read_json_file,
)

Pixels = Annotated[int, Strict(), Ge(1), Form("an integer number of pixels >= 1")]
Distortion = Annotated[
    tuple[Number, Number, Number, Number, Number],
    Form("[k1, k2, p1, p2, k3], five finite numbers (OpenCV's distortion model)"),
]
Row = tuple[Number, Number, Number, Number]
Matrix4 = Annotated[
    tuple[Row, Row, Row, Row],
    Form("a 4x4 matrix (four rows of four finite numbers), a rotation and a translation in metres"),
]
ROTATION_TOLERANCE = 1e-3  # how far R^T R may stray from I (a file's rounded figures)


@dataclass(frozen=True)
class Intrinsics:
    fx: Positive
    fy: Positive
    cx: Number
    cy: Number


@dataclass(frozen=True)
class CameraIntrinsicsFile:
    """The intrinsics part (what --calibrate writes)."""

    width: Pixels
    height: Pixels
    intrinsics: Intrinsics
    distortion: Distortion


@dataclass(frozen=True)
class CameraFile:
    """The whole camera: the intrinsics part and the camera's pose in the world."""

    width: Pixels
    height: Pixels
    intrinsics: Intrinsics
    distortion: Distortion
    world_from_camera: Matrix4

    def check(self) -> None:
        matrix = np.asarray(self.world_from_camera, dtype=np.float64)
        if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0]):
            raise FieldError("world_from_camera[3]", "must be [0, 0, 0, 1]", list(matrix[3]))
        rotation = matrix[:3, :3]
        orthonormal = np.allclose(rotation.T @ rotation, np.eye(3), atol=ROTATION_TOLERANCE)
        if not orthonormal or np.linalg.det(rotation) <= 0:
            raise FieldError(
                "world_from_camera",
                "must hold a rotation (orthonormal rows, determinant +1) in its top-left 3x3",
                matrix[:3, :3].round(6).tolist(),
            )


@dataclass(frozen=True)
class VideoCamera:
    """A camera read from a file: K (3, 3), distortion (5,), T_world_camera (4, 4)."""

    width: int
    height: int
    camera_matrix: np.ndarray  # (3, 3) [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]
    distortion: np.ndarray  # (5,) k1, k2, p1, p2, k3
    T_world_camera: np.ndarray  # (4, 4) OpenCV camera axes to the world
    source: str = "<camera>"


def _matrix(intrinsics: Intrinsics) -> np.ndarray:
    return np.array(
        [
            [intrinsics.fx, 0.0, intrinsics.cx],
            [0.0, intrinsics.fy, intrinsics.cy],
            [0.0, 0.0, 1.0],
        ]
    )


def from_json(data: object, source: str = "<camera>") -> VideoCamera:
    """A camera file's parsed JSON as a VideoCamera; a ConfigError naming `source`, the field and
    its expected form if it does not validate."""
    if isinstance(data, dict) and "world_from_camera" not in data:
        read(CameraIntrinsicsFile, data, source)  # the other fields' errors first
        raise ConfigError(
            f"{source}: world_from_camera: is required (the camera's pose in the world, a 4x4 "
            "matrix; --calibrate writes only the intrinsics)"
        )
    file = read(CameraFile, data, source)
    return VideoCamera(
        file.width,
        file.height,
        _matrix(file.intrinsics),
        np.asarray(file.distortion, dtype=np.float64),
        np.asarray(file.world_from_camera, dtype=np.float64),
        source,
    )


def load(path: str | os.PathLike[str]) -> VideoCamera:
    return from_json(read_json_file(path), str(path))


def intrinsics_json(
    width: int, height: int, camera_matrix: np.ndarray, distortion: np.ndarray
) -> dict:
    """The intrinsics part of a camera file, as JSON data."""
    k = np.asarray(camera_matrix, dtype=np.float64)
    value = CameraIntrinsicsFile(
        width,
        height,
        Intrinsics(float(k[0, 0]), float(k[1, 1]), float(k[0, 2]), float(k[1, 2])),
        tuple(float(d) for d in np.asarray(distortion, dtype=np.float64).ravel()[:5]),  # type: ignore[arg-type]
    )
    return dump(CameraIntrinsicsFile, value)


def save_intrinsics(document: dict, path: str | os.PathLike[str], overwrite: bool = False) -> None:
    """Writes the intrinsics part atomically, checked by the same schema the reader uses."""
    read(CameraIntrinsicsFile, document, str(path))
    write_atomically(path, json.dumps(document, indent=1) + "\n", overwrite)


__all__ = ["VideoCamera", "from_json", "intrinsics_json", "load", "save_intrinsics"]
