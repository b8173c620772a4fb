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

import numpy as np

from energies.files import write_atomically
from energies.validation import ConfigError, JsonReader, read_json_file

FORMAT = "omniguide.wrist_path"
VERSION = 1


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
        out: dict = {"format": FORMAT, "version": VERSION, "scene": self.scene}
        if self.anchor is not None:
            out["anchor"] = {"object": self.anchor, "position": list(self.anchor_position or ())}
        out["positions"] = self.positions.tolist()
        if self.timestamps is not None:
            out["timestamps"] = self.timestamps.tolist()
        if self.orientations is not None:
            out["orientations"] = self.orientations.tolist()
        return out


def _rows(r: JsonReader, key: str, width: int) -> np.ndarray:
    value = r.raw(key)
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        array = None
    if array is None or array.ndim != 2 or array.shape[1] != width or len(array) < 2:
        r.fail(key, f"must be a list of at least 2 rows of {width} numbers", value)
    if not np.all(np.isfinite(array)):  # type: ignore[arg-type]
        r.fail(key, "must hold finite numbers only", "NaN or infinity")
    return array  # type: ignore[return-value]


def from_json(data: object, source: str = "<wrist path>") -> WristPath:
    r = JsonReader(data, "", source)
    r.unknown({"format", "version", "scene", "anchor", "positions", "timestamps", "orientations"})
    if r.raw("format") != FORMAT:
        r.fail("format", f"must be {FORMAT!r}", r.raw("format"))
    if r.raw("version") != VERSION:
        r.fail("version", f"must be {VERSION}", r.raw("version"))
    positions = _rows(r, "positions", 3)
    timestamps = None
    if r.has("timestamps"):
        timestamps = np.asarray(r.vector("timestamps", len(positions)), dtype=np.float64)
        if not np.all(np.diff(timestamps) > 0):
            r.fail("timestamps", "must increase strictly", r.raw("timestamps"))
    orientations = _rows(r, "orientations", 4) if r.has("orientations") else None
    if orientations is not None and len(orientations) != len(positions):
        r.fail(
            "orientations", f"must have one row per position ({len(positions)})", len(orientations)
        )
    anchor = anchor_position = None
    if r.has("anchor"):
        a = JsonReader(r.raw("anchor"), "anchor", source)
        a.unknown({"object", "position"})
        anchor, anchor_position = a.text("object"), a.vec3("position")
    scene = r.raw("scene", None)
    if scene is not None and not isinstance(scene, str):
        r.fail("scene", "must be a scene name or null", scene)
    return WristPath(positions, timestamps, orientations, scene, anchor, anchor_position)


def load(path: str | os.PathLike[str]) -> WristPath:
    return from_json(read_json_file(path), str(path))


def save(path_value: WristPath, path: str | os.PathLike[str], overwrite: bool = False) -> None:
    """Writes the path atomically; one that `load` would refuse (an infinite timestamp, say)
    raises the same ConfigError, naming the file and the field, and nothing is written."""
    document = path_value.to_json()
    from_json(document, str(path))
    write_atomically(path, json.dumps(document, indent=1) + "\n", overwrite)


__all__ = ["ConfigError", "WristPath", "from_json", "load", "save"]
