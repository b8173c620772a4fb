"""The barrier shell as a surface: where the distance field crosses the barrier d.

The field is sampled on a regular grid; each sample stands for a cube of the grid's spacing, and
the shell is every square face between a sample inside the barrier (distance < d) and a neighbour
outside it. The surface is blocky (it lies within half a spacing of the true one) but it needs no
marching-cubes library and is exactly the set of cells the barrier separates. Shown translucent,
it lets the cloud and the arm be seen through it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

# the square face perpendicular to each axis: its corners as offsets along the other two axes
_CORNERS = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]], dtype=np.float64) / 2


@dataclass(frozen=True)
class ShellMesh:
    vertices: np.ndarray  # (4F, 3) float32, four corners per face
    faces: np.ndarray  # (2F, 3) int32 triangles
    centres: np.ndarray  # (F, 3) float32, the centre of each square face


def barrier_shell(
    distance: np.ndarray, lower: np.ndarray, spacing: float, barrier: float
) -> ShellMesh:
    """`distance` (nx, ny, nz): the field at lower + spacing·(i, j, k); the faces between the
    samples with distance < `barrier` and their neighbours with distance ≥ `barrier`."""
    if distance.ndim != 3:
        raise ValueError(f"barrier_shell: distance must be a 3-D grid, got shape {distance.shape}")
    inside = distance < barrier
    lower = np.asarray(lower, dtype=np.float64)
    centres, corners = [], []
    for axis in range(3):
        a = np.moveaxis(inside, axis, 0)
        crossing = a[:-1] != a[1:]  # between sample i and i + 1 along the axis
        others = [k for k in range(3) if k != axis]
        moved = np.argwhere(crossing).astype(np.float64)  # (F, 3) in the order (axis, *others)
        moved[:, 0] += 0.5  # halfway between the two samples
        index = np.empty_like(moved)
        index[:, [axis, *others]] = moved  # back to (x, y, z)
        centre = lower + spacing * index
        offsets = np.zeros((4, 3))
        offsets[:, others] = _CORNERS * spacing
        centres.append(centre)
        corners.append(centre[:, None, :] + offsets[None])
    centre = np.concatenate(centres)
    vertices = np.concatenate(corners).reshape(-1, 3)
    first = 4 * np.arange(len(centre))[:, None]
    faces = np.concatenate([first + [0, 1, 2], first + [0, 2, 3]], axis=1).reshape(-1, 3)
    return ShellMesh(vertices.astype(np.float32), faces.astype(np.int32), centre.astype(np.float32))


def field_shell(
    field: Callable[[torch.Tensor], torch.Tensor],
    lower: Sequence[float],
    upper: Sequence[float],
    spacing: float,
    barrier: float,
) -> ShellMesh:
    """The barrier shell of `field` (CPU points (P, 3) in, CPU distances (P,) out) sampled on the
    grid of `spacing` over the box [lower, upper)."""
    lo, hi = np.array(lower), np.array(upper)
    axes = [np.arange(lo[i], hi[i], spacing) for i in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), -1).astype(np.float32)
    with torch.no_grad():
        distance = field(torch.from_numpy(grid.reshape(-1, 3))).numpy()
    return barrier_shell(distance.reshape(grid.shape[:3]), lo, spacing, barrier)
