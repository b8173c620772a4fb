"""Wrist paths from files a hand tracker exports, and the studio's smoothing and resampling.

Accepted: our JSON (studio.wrist.path), a JSON list of [x, y, z] or [x, y, z, t] rows, CSV with 3
or 4 numeric columns (an optional header line), and NPY arrays of shape (N, 3) or (N, 4). A 4th
column is the timestamp in seconds.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np

from studio.wrist.path import WristPath, smooth
from studio.wrist.path import from_json as wrist_from_json


def _from_rows(rows: np.ndarray, source: str) -> WristPath:
    if rows.ndim != 2 or rows.shape[1] not in (3, 4):
        raise ValueError(
            f"{source}: expected N rows of x, y, z (and optionally t), got shape {rows.shape}"
        )
    if len(rows) < 2:
        raise ValueError(f"{source}: a wrist path needs at least 2 points, got {len(rows)}")
    if not np.all(np.isfinite(rows)):
        raise ValueError(f"{source}: the path holds NaN or infinite values")
    stamps = rows[:, 3] if rows.shape[1] == 4 else None
    if stamps is not None and not np.all(np.diff(stamps) > 0):
        raise ValueError(f"{source}: column 4 (timestamps) must increase strictly")
    return WristPath(rows[:, :3].astype(np.float64), stamps)


__all__ = ["parse_wrist_file", "resample", "smooth"]


def parse_wrist_file(name: str, content: bytes) -> WristPath:
    suffix = Path(name).suffix.lower()
    if suffix == ".npy":
        try:
            rows = np.load(io.BytesIO(content), allow_pickle=False)
        except (ValueError, EOFError) as error:  # an empty or cut file ends early
            raise ValueError(f"{name}: not a NumPy array file ({error})") from None
        return _from_rows(np.asarray(rows, dtype=np.float64), name)
    text = content.decode("utf-8", errors="replace")
    if suffix == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as error:
            raise ValueError(f"{name}: not JSON ({error})") from None
        if isinstance(data, dict):
            return wrist_from_json(data, name)
        try:
            rows = np.asarray(data, dtype=np.float64)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected a list of [x, y, z] rows") from None
        return _from_rows(rows, name)
    if suffix == ".csv":
        try:
            lines = [row for row in csv.reader(io.StringIO(text, newline="")) if row]
        except csv.Error as error:  # stray carriage returns, NUL bytes
            raise ValueError(f"{name}: not a CSV table ({error})") from None
        try:
            float(lines[0][0])
        except (ValueError, IndexError):
            lines = lines[1:]  # a header
        try:
            rows = np.array([[float(v) for v in row] for row in lines])
        except ValueError as error:
            raise ValueError(f"{name}: a row is not numeric ({error})") from None
        return _from_rows(rows, name)
    raise ValueError(f"{name}: expected a .json, .csv or .npy wrist path")


def resample(positions: np.ndarray, spacing: float = 0.01) -> np.ndarray:
    """Points every `spacing` metres along the path (ends kept)."""
    steps = np.linalg.norm(np.diff(positions, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    if arc[-1] <= 0:
        return positions[[0, -1]].copy()
    count = max(2, int(np.ceil(arc[-1] / spacing)) + 1)
    at = np.linspace(0.0, arc[-1], count)
    return np.stack([np.interp(at, arc, positions[:, i]) for i in range(3)], axis=1)
