"""User point clouds for the studio: .ply (ours) or .pcd (open3d), checked and down-sampled.

Large clouds are reduced twice: to at most DISPLAY_POINTS for the browser, and on a FIELD_VOXEL
grid for the distance field; both counts are shown. Bad input raises ValueError with the file name.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from studio.perception.cloud import Cloud, voxel_down_sample
from studio.perception.ply import read_ply

DISPLAY_POINTS = 200_000
FIELD_VOXEL = 0.01  # metres
MAX_POINTS = 5_000_000  # more is refused (down-sample it first): 10M points would stall the studio


@dataclass(frozen=True)
class LoadedCloud:
    source: str
    points: np.ndarray  # (N, 3) for the field, voxel down-sampled
    colours: np.ndarray  # (N, 3) uint8
    display_points: np.ndarray  # (M, 3) at most DISPLAY_POINTS
    display_colours: np.ndarray
    original_count: int


def _read_pcd(path: Path) -> Cloud:
    from studio.perception.open3d_import import o3d

    pcd = o3d.io.read_point_cloud(path, format="pcd")
    points = np.asarray(pcd.points, dtype=np.float32)
    if pcd.has_colors():
        colours = (np.asarray(pcd.colors) * 255).clip(0, 255).astype(np.uint8)
    else:
        colours = np.full((len(points), 3), 180, np.uint8)
    return Cloud(points, colours)


def prepare_cloud(cloud: Cloud, source: str) -> LoadedCloud:
    if len(cloud) == 0:
        raise ValueError(f"{source}: the cloud has no points")
    if len(cloud) > MAX_POINTS:
        raise ValueError(f"{source}: {len(cloud)} points; at most {MAX_POINTS} are accepted")
    if not np.all(np.isfinite(cloud.points)):
        bad = int((~np.isfinite(cloud.points).all(axis=1)).sum())
        raise ValueError(f"{source}: {bad} points have NaN or infinite coordinates")
    reduced = voxel_down_sample(Cloud(cloud.points, cloud.colours), FIELD_VOXEL)
    show = cloud
    if len(cloud) > DISPLAY_POINTS:
        pick = np.random.default_rng(0).choice(len(cloud), DISPLAY_POINTS, replace=False)
        show = cloud.select(np.sort(pick))
    return LoadedCloud(
        source, reduced.points, reduced.colours, show.points, show.colours, len(cloud)
    )


def load_cloud_file(path: str | os.PathLike[str]) -> LoadedCloud:
    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{p}: no such file")
    suffix = p.suffix.lower()
    if suffix == ".ply":
        cloud = read_ply(p)  # rejects NaN points and malformed files, naming the file
    elif suffix == ".pcd":
        cloud = _read_pcd(p)
    else:
        raise ValueError(f"{p}: expected a .ply or .pcd point cloud")
    return prepare_cloud(cloud, str(p))


def load_cloud_bytes(name: str, content: bytes) -> LoadedCloud:
    """An uploaded file: written to a temporary file of the same suffix, then read."""
    suffix = Path(name).suffix.lower()
    if suffix not in (".ply", ".pcd"):
        raise ValueError(f"{name}: expected a .ply or .pcd point cloud")
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder) / f"upload{suffix}"
        tmp.write_bytes(content)
        try:
            return load_cloud_file(tmp)
        except ValueError as error:
            raise ValueError(str(error).replace(str(tmp), name)) from None
