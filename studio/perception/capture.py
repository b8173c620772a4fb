"""Capturing a shipped scene's point cloud to a .ply file (what `omniguide capture` runs)."""

from __future__ import annotations

from pathlib import Path

from studio.perception.cloud import scene_cloud
from studio.perception.ply import write_ply
from studio.sim.scene import load_named
from studio.sim.world import World


def capture(
    scene_name: str,
    seed: int,
    out: Path,
    voxel_size: float = 0.01,
    overwrite: bool = False,
) -> int:
    """Renders every camera of scene `scene_name` (randomised by `seed`), fuses the views with the
    robot removed, down-samples to `voxel_size` metres and writes a binary .ply to `out`.

    Returns the number of points written. Raises FileExistsError if `out` exists and `overwrite`
    is false, and ConfigError for an unknown scene.
    """
    with World(load_named(scene_name, seed=seed)) as world:
        cloud = scene_cloud(world, voxel_size=voxel_size)
    write_ply(out, cloud, overwrite=overwrite)
    return len(cloud)
