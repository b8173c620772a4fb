"""Human wrist paths as files: positions (N, 3) in metres, optional timestamps and orientations.

Format (JSON, versioned):
    {"format": "omniguide.wrist_path", "version": 1, "scene": "drawer",
     "anchor": {"object": "cabinet", "position": [x, y, z]},      # optional
     "positions": [[x, y, z], ...], "timestamps": [s, ...],        # timestamps optional
     "orientations": [[w, x, y, z], ...]}                          # optional, unit quaternions

A path with an anchor was recorded beside that object; `placed` moves it with the object, so one
recording serves every randomised placement of the scene.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from typing import Annotated

import numpy as np
from annotated_types import MinLen
from pydantic import Strict

from energies.files import write_atomically
from energies.validation import (
    ConfigError,
    FieldError,
    Form,
    Number,
    Text,
    Vec3,
    dump,
    envelope,
    read,
    read_envelope,
    read_json_file,
)

FORMAT = "omniguide.wrist_path"
VERSION = 1

Quaternion = Annotated[
    tuple[Number, Number, Number, Number], Form("[w, x, y, z], four finite numbers")
]


@dataclass(frozen=True)
class Anchor:
    object: Text
    position: Vec3


@dataclass(frozen=True)
class WristPathFile:
    """The file's schema (what follows "format" and "version"); WristPath is its value."""

    positions: Annotated[tuple[Vec3, ...], MinLen(2)]
    scene: Annotated[str, Strict()] | None = None
    anchor: Anchor | None = None
    timestamps: tuple[Number, ...] | None = None
    orientations: Annotated[tuple[Quaternion, ...], MinLen(2)] | None = None

    def check(self) -> None:
        n = len(self.positions)
        if self.timestamps is not None:
            if len(self.timestamps) != n:
                raise FieldError(
                    "timestamps", f"must be a list of {n} finite numbers", list(self.timestamps)
                )
            if any(b <= a for a, b in zip(self.timestamps[:-1], self.timestamps[1:], strict=True)):
                raise FieldError("timestamps", "must increase strictly", list(self.timestamps))
        if self.orientations is not None and len(self.orientations) != n:
            expected = f"must have one row per position ({n})"
            raise FieldError("orientations", expected, len(self.orientations))


@dataclass(frozen=True)
class WristPath:
    positions: np.ndarray  # (N, 3) world frame, metres
    timestamps: np.ndarray | None = None  # (N,) seconds, increasing
    orientations: np.ndarray | None = None  # (N, 4) wxyz
    scene: str | None = None
    anchor: str | None = None  # the scene object the path moves with
    anchor_position: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        n = len(self.positions)
        if self.positions.shape != (n, 3) or n < 2:
            raise ValueError(
                f"a wrist path needs (N, 3) positions, N >= 2, got {self.positions.shape}"
            )
        if not np.all(np.isfinite(self.positions)):
            raise ValueError("a wrist path's positions must be finite")
        if self.timestamps is not None:
            if self.timestamps.shape != (n,) or not np.all(np.diff(self.timestamps) > 0):
                raise ValueError(f"timestamps must be ({n},) and strictly increasing")
        if self.orientations is not None and self.orientations.shape != (n, 4):
            raise ValueError(f"orientations must be ({n}, 4) wxyz quaternions")
        if (self.anchor is None) != (self.anchor_position is None):
            raise ValueError("an anchor needs both its object and its position")

    def placed(self, anchor_now: np.ndarray | None) -> np.ndarray:
        """Positions moved by the anchor object's displacement since recording."""
        if self.anchor_position is None or anchor_now is None:
            return self.positions
        return self.positions + (np.asarray(anchor_now) - np.asarray(self.anchor_position))

    def to_json(self) -> dict:
        anchor = None
        if self.anchor is not None and self.anchor_position is not None:
            anchor = Anchor(self.anchor, self.anchor_position)
        value = WristPathFile(
            positions=tuple(map(tuple, self.positions.tolist())),
            scene=self.scene,
            anchor=anchor,
            timestamps=None if self.timestamps is None else tuple(self.timestamps.tolist()),
            orientations=None
            if self.orientations is None
            else tuple(map(tuple, self.orientations.tolist())),
        )
        body = dump(WristPathFile, value, omit_null=True)
        return envelope(FORMAT, VERSION, {"scene": self.scene, **body})


def from_json(data: object, source: str = "<wrist path>") -> WristPath:
    _, body = read_envelope(data, source, FORMAT, (VERSION,))
    file = read(WristPathFile, body, source, also_known=("format", "version"))

    def array(rows: tuple | None) -> np.ndarray | None:
        return None if rows is None else np.asarray(rows, dtype=np.float64)

    positions = np.asarray(file.positions, dtype=np.float64)
    anchor = file.anchor
    return WristPath(
        positions,
        array(file.timestamps),
        array(file.orientations),
        file.scene,
        None if anchor is None else anchor.object,
        None if anchor is None else anchor.position,
    )


def load(path: str | os.PathLike[str]) -> WristPath:
    return from_json(read_json_file(path), str(path))


def save(path_value: WristPath, path: str | os.PathLike[str], overwrite: bool = False) -> None:
    """Writes the path atomically; one that `load` would refuse (an infinite timestamp, say)
    raises the same ConfigError, naming the file and the field, and nothing is written."""
    document = path_value.to_json()
    from_json(document, str(path))
    write_atomically(path, json.dumps(document, indent=1) + "\n", overwrite)


def smooth(positions: np.ndarray, window: int = 5) -> np.ndarray:
    """Centred moving average over `window` points, narrowed near the ends so that it stays
    symmetric (a straight, evenly sampled path is left exactly as it was; the ends stay put)."""
    n = len(positions)
    out = positions.astype(np.float64).copy()
    for i in range(n):
        half = min(window // 2, i, n - 1 - i)
        out[i] = positions[i - half : i + half + 1].mean(axis=0)
    return out


__all__ = ["ConfigError", "WristPath", "from_json", "load", "save", "smooth"]
