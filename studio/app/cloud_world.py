"""A static world from a point cloud alone: occupied voxels become one concave box mesh.

An uploaded cloud has no scene file, so there are no objects to load; contacts with this mesh are
what the safety check sees. Points within the table's top layer are left to the table itself.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from studio.sim.scene import Scene
from studio.sim.world import World

# The 8 corners of a unit cube and its 12 outward triangles.
CORNERS = np.array(
    [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float
)
TRIANGLES = np.array(
    [
        [0, 2, 1], [0, 3, 2], [4, 5, 6], [4, 6, 7], [0, 1, 5], [0, 5, 4],
        [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6], [3, 0, 4], [3, 4, 7],
    ]
)  # fmt: skip


def voxel_mesh(points: np.ndarray, voxel: float = 0.02) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (8V, 3) and faces (12V, 3) of one box per occupied voxel."""
    if len(points) == 0:
        raise ValueError("an empty cloud has no geometry to build a world from")
    cells = np.unique(np.floor(np.asarray(points, float) / voxel).astype(np.int64), axis=0)
    vertices = (cells[:, None, :] + CORNERS[None]).reshape(-1, 3) * voxel
    faces = (TRIANGLES[None] + 8 * np.arange(len(cells))[:, None, None]).reshape(-1, 3)
    return vertices, faces


def cloud_obstacles(points: np.ndarray, table_top: float, voxel: float = 0.02) -> np.ndarray:
    """The points that stand above the table top (the table is in the world already)."""
    return points[points[:, 2] > table_top + voxel]


def cloud_world(scene: Scene, points: np.ndarray) -> World:
    """The scene's table and robot only, and the cloud rebuilt as voxel boxes so that contacts
    with what the cloud shows are still detected."""
    bare = replace(scene, objects=(), placements=(), target_from=(), drawer_from=(), dynamic=None)
    world = World(bare)
    top = scene.table_centre[2] + scene.table_size[2] / 2.0
    solid = cloud_obstacles(points, top)
    if len(solid):
        world.add_static_mesh("cloud", *voxel_mesh(solid))
    return world
