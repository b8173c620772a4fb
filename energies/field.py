"""Distance fields: a voxel field from a point cloud, analytic sphere repellers, and their union.

A field maps world points (..., 3) to the distance (metres) to the nearest obstacle. The voxel
field is unsigned (a cloud has no inside): 0 on occupied voxels. Repellers are signed (negative
inside the sphere). The union is the minimum.

Voxel field, as in the paper: occupancy from the cloud, Euclidean distance transform (scipy) over
voxel centres, gradient by central finite differences on the grid; continuous queries interpolate
both trilinearly. With gradient="smooth" (default) autograd uses that interpolated finite-difference
gradient, which is continuous across voxel faces; with gradient="exact" it differentiates the
trilinear interpolant itself (piecewise, discontinuous at faces; what float64 gradcheck verifies).

Outside the grid (beyond the box of voxel centres) the distance is the value at the nearest point
of the box plus the distance to the box: continuous, exact on the box, and an upper bound of the
true distance to the obstacles inside the grid. Cloud points outside the bounds are dropped.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal, NamedTuple, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from torch import Tensor

NO_OBSTACLE_DISTANCE = 1e3  # metres, the value of a grid with no occupied voxel
# Memory allowed for a field's per-cell corner table (the fused step's interpolation): a 2 cm grid
# over the workspace takes about 22 MB; a finer grid falls back to grid_sample.
CORNER_TABLE_BYTES = 64 * 2**20
# Building that table costs about as much as the distance transform (20-30 ms at 2 cm) and saves
# about 0.5 ms per fused step, so a field builds it only after this many fused queries (a guided
# chunk makes 12: a field reused across chunks, as FieldCache keeps it in a static scene).
CORNER_TABLE_AFTER = 40


class DistanceField(Protocol):
    def __call__(self, points: Tensor) -> Tensor:
        """(..., 3) world points -> (...) distance to the nearest obstacle in metres."""
        ...


def _safe_norm(v: Tensor, eps: float = 1e-12) -> Tensor:
    return torch.sqrt((v * v).sum(-1) + eps)


@dataclass(frozen=True)
class SphereRepeller:
    """A spherical obstacle the user places: signed distance ‖x − c‖ − r."""

    centre: tuple[float, float, float]
    radius: float

    def __post_init__(self) -> None:
        if not self.radius >= 0.0:
            raise ValueError(f"SphereRepeller.radius must be a number >= 0, got {self.radius}")

    def __call__(self, points: Tensor) -> Tensor:
        centre = torch.as_tensor(self.centre, dtype=points.dtype, device=points.device)
        return _safe_norm(points - centre) - self.radius


def _sample(volume: Tensor, grid: Tensor) -> Tensor:
    """Trilinear samples (P, C) of a (1, C, X, Y, Z) volume at grid points (P, 3) in [-1, 1]."""
    # grid_sample reads the last grid axis as (W, H, D) = (Z, Y, X): reverse ours.
    picked = F.grid_sample(
        volume, grid.flip(-1).view(1, -1, 1, 1, 3), mode="bilinear", align_corners=True
    )
    return picked.view(volume.shape[1], -1).T


class _SmoothTrilinear(torch.autograd.Function):
    """Distance interpolated from the value grid; its gradient from the finite-difference grid.

    The gradient grid is only sampled in backward, so queries without autograd (initial-noise
    selection, drawing) cost one single-channel interpolation.
    """

    @staticmethod
    def forward(ctx, grid, values, gradients, scale):  # type: ignore[override]
        ctx.save_for_backward(grid, gradients, scale)
        return _sample(values, grid)[:, 0]

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_out):  # type: ignore[override]
        grid, gradients, scale = ctx.saved_tensors
        # d value / d grid = (d value / d x) * (d x / d grid); the caller's grid is x * scale + c.
        # Only points with an upstream gradient are sampled: beyond the barrier most have none.
        active = torch.nonzero(grad_out).squeeze(1)
        grad_grid = torch.zeros_like(grid)
        if active.numel() > 0:
            slope = _sample(gradients, grid.index_select(0, active)) / scale
            grad_grid.index_copy_(0, active, grad_out.index_select(0, active)[:, None] * slope)
        return grad_grid, None, None, None


class BoxQuery(NamedTuple):
    """What VoxelDistanceField.bounded() finds for points (3, P); select() takes a subset.

    Coordinates come first (3, P) so that every operation runs along the long axis; `packed` holds
    what interpolation needs in one tensor, so a subset is a single gather."""

    bound: Tensor  # (P,) a lower bound of the distance
    # (8, P): rows 0-2 the offset from the nearest point of the box of voxel centres (0 inside it),
    # 3 its length (softened as __call__ softens it), 4-6 that box point in voxels from the first
    # centre, 7 the flat index of its cell of centres (exact in floating point)
    packed: Tensor

    def select(self, index: Tensor) -> BoxQuery:
        return BoxQuery(self.bound.index_select(0, index), self.packed.index_select(1, index))


def occupancy(
    points: np.ndarray | Tensor,
    lower: Sequence[float],
    upper: Sequence[float],
    voxel_size: float,
) -> np.ndarray:
    """(X, Y, Z) bool: the voxels of the box [lower, upper] holding a point of the cloud (N, 3);
    non-finite points and points outside the box are dropped. A field depends on its cloud only
    through this grid."""
    cloud = points.detach().cpu().numpy() if isinstance(points, Tensor) else np.asarray(points)
    if cloud.ndim != 2 or cloud.shape[1] != 3:
        raise ValueError(f"points must be an (N, 3) array, got shape {cloud.shape}")
    if not voxel_size > 0:
        raise ValueError(f"voxel_size must be > 0 metres, got {voxel_size}")
    lo = np.asarray(lower, dtype=np.float64)
    hi = np.asarray(upper, dtype=np.float64)
    if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
        raise ValueError(f"bounds must be 3 numbers each with upper > lower, got {lower}, {upper}")
    # The tolerance keeps a span of k voxels at k despite rounding (0.6 / 0.02 = 30.0000…04).
    dims = np.maximum(np.ceil((hi - lo) / voxel_size - 1e-9).astype(np.int64), 2)
    cloud = cloud[np.isfinite(cloud).all(axis=1)]
    index = np.floor((cloud - lo) / voxel_size).astype(np.int64)
    inside = np.all((index >= 0) & (index < dims), axis=1)
    index = index[inside]
    occupied = np.zeros(int(np.prod(dims)), dtype=bool)
    occupied[np.ravel_multi_index(index.T, tuple(dims))] = True
    return occupied.reshape(tuple(dims))


class VoxelDistanceField:
    """Unsigned distance to a point cloud on a voxel grid, queried trilinearly (see module doc)."""

    def __init__(
        self,
        distance: Tensor,
        gradient_grid: Tensor,
        lower: Tensor,
        voxel_size: float,
        gradient: Literal["smooth", "exact"] = "smooth",
        occupied_voxels: int = 0,
    ) -> None:
        """distance (X, Y, Z) and gradient_grid (3, X, Y, Z) at the voxel centres."""
        if gradient not in ("smooth", "exact"):
            raise ValueError(f"gradient must be one of {{smooth, exact}}, got {gradient!r}")
        self.shape = (int(distance.shape[0]), int(distance.shape[1]), int(distance.shape[2]))
        self._values = distance[None, None].contiguous()  # (1, 1, X, Y, Z)
        self._gradients = gradient_grid[None].contiguous()  # (1, 3, X, Y, Z)
        self.lower = lower  # (3,) corner of the grid (not a centre)
        self.voxel_size = float(voxel_size)
        self.gradient = gradient
        self.occupied_voxels = occupied_voxels
        dims = torch.tensor(self.shape, dtype=lower.dtype, device=lower.device)
        self._first_centre = lower + 0.5 * voxel_size
        self._last_centre = lower + (dims - 0.5) * voxel_size
        self._to_grid = 2.0 / (self._last_centre - self._first_centre)  # metres -> [-1, 1]
        self._voxels_to_grid = 2.0 / (dims - 1.0)  # voxels from the first centre -> [-1, 1]
        self._cell_minimum: Tensor | None = None
        self._corners: Tensor | None = None
        self._fused_queries = 0  # value_and_slope calls, for CORNER_TABLE_AFTER
        cells = [s - 1 for s in self.shape]
        like = {"dtype": lower.dtype, "device": lower.device}
        self._last_cell = torch.tensor(cells, **like) - 1.0
        # Flat cell indices are formed in floating point: exact below 2**24 cells in float32.
        exact = like["dtype"] if cells[0] * cells[1] * cells[2] < 2**24 else torch.float64
        self._cell_strides = torch.tensor(
            [cells[1] * cells[2], cells[2], 1], dtype=exact, device=lower.device
        )

    @property
    def distance_grid(self) -> Tensor:
        """(X, Y, Z) distances at the voxel centres lower + (i + 0.5) voxel_size."""
        return self._values[0, 0]

    @classmethod
    def from_points(
        cls,
        points: np.ndarray | Tensor,
        lower: Sequence[float],
        upper: Sequence[float],
        voxel_size: float,
        gradient: Literal["smooth", "exact"] = "smooth",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> VoxelDistanceField:
        """Builds the field of a cloud (N, 3) over the box [lower, upper] at `voxel_size` metres."""
        occupied = occupancy(points, lower, upper, voxel_size)
        return cls.from_occupancy(occupied, lower, voxel_size, gradient, dtype, device)

    @classmethod
    def from_occupancy(
        cls,
        occupied: np.ndarray,
        lower: Sequence[float],
        voxel_size: float,
        gradient: Literal["smooth", "exact"] = "smooth",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> VoxelDistanceField:
        """The field of an occupancy grid (X, Y, Z) whose corner is `lower` (see occupancy())."""
        count = int(occupied.sum())
        if count == 0:
            distance = np.full(occupied.shape, NO_OBSTACLE_DISTANCE, dtype=np.float32)
        else:
            distance = ndimage.distance_transform_edt(~occupied, sampling=voxel_size)
            distance = np.asarray(distance, dtype=np.float32)
        grads = np.stack(np.gradient(distance, voxel_size))
        return cls(
            torch.from_numpy(distance).to(dtype=dtype, device=device),
            torch.from_numpy(grads).to(dtype=dtype, device=device),
            torch.as_tensor(np.asarray(lower, dtype=np.float64), dtype=dtype, device=device),
            voxel_size,
            gradient,
            count,
        )

    def cell_minimum(self) -> Tensor:
        """(X-1)(Y-1)(Z-1) flat: the least distance at the 8 centres of each cell, so a lower bound
        of the trilinear distance anywhere in that cell (cached; the fused step's cheap test)."""
        if self._cell_minimum is None:
            # Three pairwise minima, one axis each: the same values as a 2×2×2 min-pool (a minimum
            # is exact), at a small part of max_pool3d's cost on a CPU thread; a new field per
            # re-plan builds this once.
            lowest = self._values[0, 0]
            lowest = torch.minimum(lowest[:-1], lowest[1:])
            lowest = torch.minimum(lowest[:, :-1], lowest[:, 1:])
            lowest = torch.minimum(lowest[:, :, :-1], lowest[:, :, 1:])
            self._cell_minimum = lowest.reshape(-1).contiguous()
        return self._cell_minimum

    def cell_corners(self) -> Tensor | None:
        """(C, 32): per cell its 8 corners' distances (0-7) and then their gradients (3 x 8),
        corner a·4 + b·2 + c at offset (a, b, c); cached, None for grids whose table would exceed
        CORNER_TABLE_BYTES. One row gather and one small matmul then interpolate a point, faster
        than grid_sample's 3-D CPU kernel once the table is built (see CORNER_TABLE_AFTER)."""
        if self._corners is None:
            x, y, z = self.shape
            cells = (x - 1) * (y - 1) * (z - 1)
            if cells * 32 * self._values.element_size() > CORNER_TABLE_BYTES:
                return None
            grids = torch.cat([self._values[0], self._gradients[0]])  # (4, X, Y, Z)
            corners = [
                grids[:, a : x - 1 + a, b : y - 1 + b, c : z - 1 + c].reshape(4, cells)
                for a in (0, 1)
                for b in (0, 1)
                for c in (0, 1)
            ]
            # cell-major (C, 32): a gather reads one contiguous row per point
            self._corners = torch.stack(corners, 1).reshape(32, cells).T.contiguous()
        return self._corners

    def fused_query_table(self) -> Tensor | None:
        """Counts one fused query and says how to interpolate it: the corner table once
        CORNER_TABLE_AFTER queries have been made (and it fits), else None (the grids)."""
        self._fused_queries += 1
        if self._fused_queries <= CORNER_TABLE_AFTER:
            return self._corners
        return self.cell_corners()

    def bounded(self, points: Tensor) -> BoxQuery:
        """For points (3, P), coordinates first: what the fused step reads of them (BoxQuery),
        with a lower bound of the distance from cell_minimum()."""
        first, last = self._first_centre[:, None], self._last_centre[:, None]
        inside = torch.minimum(torch.maximum(points, first), last)
        offset = points - inside
        length = torch.sqrt((offset * offset).sum(0, keepdim=True) + 1e-12)  # _safe_norm
        position = (inside - first) / self.voxel_size  # voxels from the first centre
        cell = position.floor().nan_to_num_(nan=0.0).clamp_(min=0.0)  # a NaN point: cell 0
        cell = torch.minimum(cell, self._last_cell[:, None])
        index = self._cell_strides @ cell.to(self._cell_strides.dtype)
        bound = self.cell_minimum().index_select(0, index.long()) + (length[0] - 1e-6)
        packed = torch.cat([offset, length, position, index.to(points.dtype)[None]])
        return BoxQuery(bound, packed)

    def value_and_slope(self, query: BoxQuery, slope: bool) -> tuple[Tensor, Tensor | None]:
        """Distance (P,) at the points of a bounded() query and, with `slope`, its gradient (3, P)
        as autograd takes it of __call__ with gradient="smooth"."""
        offset, length, position = query.packed[:3], query.packed[3], query.packed[4:7]
        corners = self.fused_query_table()
        if corners is None:  # grid_sample on the grids themselves
            grid = (position * self._voxels_to_grid[:, None] - 1.0).T
            value = _sample(self._values, grid)[:, 0] + (length - 1e-6)
            if not slope:
                return value, None
            sampled = _sample(self._gradients, grid).T
            return value, sampled * (offset == 0.0) + offset / length
        cell = query.packed[7].long()
        low = torch.minimum(position.floor().clamp_(min=0.0), self._last_cell[:, None])
        fraction = position - low
        pairs = torch.stack([1.0 - fraction, fraction])  # (2, 3, P): low and high corner weights
        weights = (
            pairs[:, None, None, 0] * pairs[None, :, None, 1] * pairs[None, None, :, 2]
        ).reshape(8, -1)
        weights = weights.T.contiguous()  # (P, 8), as the gathered rows
        if not slope:
            value = (corners[:, :8].index_select(0, cell) * weights).sum(-1)
            return value + (length - 1e-6), None
        rows = corners.index_select(0, cell).view(-1, 4, 8)
        interpolated = torch.bmm(rows, weights[:, :, None]).view(-1, 4).T  # distance, gradient
        # the clamp passes the gradient where the point lies on the box (its offset is 0 there)
        slope_value = interpolated[1:] * (offset == 0.0) + offset / length
        return interpolated[0] + (length - 1e-6), slope_value

    def __call__(self, points: Tensor) -> Tensor:
        if points.shape[-1] != 3:
            raise ValueError(f"query points must be (..., 3), got shape {tuple(points.shape)}")
        batch = points.shape[:-1]
        flat = points.reshape(-1, 3).to(self._values.dtype)
        inside = torch.clamp(flat, min=self._first_centre, max=self._last_centre)
        outside = _safe_norm(flat - inside) - 1e-6  # 0 (to 1e-12) inside the box
        grid = (inside - self._first_centre) * self._to_grid - 1.0
        if self.gradient == "exact":
            value = _sample(self._values, grid)[:, 0]
        else:
            value = _SmoothTrilinear.apply(grid, self._values, self._gradients, self._to_grid)
        return (value + outside).reshape(batch)


@dataclass(frozen=True)
class UnionField:
    """Minimum over fields: the scene's voxel field and the user's repellers.

    With no field at all the distance is NO_OBSTACLE_DISTANCE everywhere (nothing to avoid)."""

    fields: tuple[DistanceField, ...]

    def __call__(self, points: Tensor) -> Tensor:
        if not self.fields:
            return torch.full_like(points[..., 0], NO_OBSTACLE_DISTANCE)
        values = [f(points) for f in self.fields]
        if len(values) == 1:
            return values[0]
        return torch.stack(values, 0).amin(0)
