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
from typing import Literal, Protocol

import numpy as np
import torch
import torch.nn.functional as F
from scipy import ndimage
from torch import Tensor

NO_OBSTACLE_DISTANCE = 1e3  # metres, the value of a grid with no occupied voxel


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
        self._cell_minimum: Tensor | None = None
        cells = [s - 1 for s in self.shape]
        like = {"dtype": lower.dtype, "device": lower.device}
        self._zero_cell = torch.zeros(3, **like)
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
        cloud = points.detach().cpu().numpy() if isinstance(points, Tensor) else np.asarray(points)
        if cloud.ndim != 2 or cloud.shape[1] != 3:
            raise ValueError(f"points must be an (N, 3) array, got shape {cloud.shape}")
        if not voxel_size > 0:
            raise ValueError(f"voxel_size must be > 0 metres, got {voxel_size}")
        lo = np.asarray(lower, dtype=np.float64)
        hi = np.asarray(upper, dtype=np.float64)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(hi > lo):
            raise ValueError(
                f"bounds must be 3 numbers each with upper > lower, got {lower}, {upper}"
            )
        # The tolerance keeps a span of k voxels at k despite rounding (0.6 / 0.02 = 30.0000…04).
        dims = np.maximum(np.ceil((hi - lo) / voxel_size - 1e-9).astype(np.int64), 2)
        cloud = cloud[np.isfinite(cloud).all(axis=1)]
        index = np.floor((cloud - lo) / voxel_size).astype(np.int64)
        inside = np.all((index >= 0) & (index < dims), axis=1)
        index = index[inside]
        occupied = np.zeros(int(np.prod(dims)), dtype=bool)
        occupied[np.ravel_multi_index(index.T, tuple(dims))] = True
        occupied = occupied.reshape(tuple(dims))
        count = int(occupied.sum())
        if count == 0:
            distance = np.full(tuple(dims), NO_OBSTACLE_DISTANCE, dtype=np.float32)
        else:
            distance = ndimage.distance_transform_edt(~occupied, sampling=voxel_size)
            distance = np.asarray(distance, dtype=np.float32)
        grads = np.stack(np.gradient(distance, voxel_size))
        return cls(
            torch.from_numpy(distance).to(dtype=dtype, device=device),
            torch.from_numpy(grads).to(dtype=dtype, device=device),
            torch.as_tensor(lo, dtype=dtype, device=device),
            voxel_size,
            gradient,
            count,
        )

    def cell_minimum(self) -> Tensor:
        """(X-1)(Y-1)(Z-1) flat: the least distance at the 8 centres of each cell, so a lower bound
        of the trilinear distance anywhere in that cell (cached; the fused step's cheap test)."""
        if self._cell_minimum is None:
            lowest = -F.max_pool3d(-self._values, kernel_size=2, stride=1)
            self._cell_minimum = lowest.reshape(-1).contiguous()
        return self._cell_minimum

    def bounded(self, flat: Tensor) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """For points (P, 3): their nearest box points (P, 3), the offsets from those (P, 3), the
        offsets' softened lengths (P,) and a lower bound (P,) of the distance, from
        cell_minimum(); the first three as __call__ computes them."""
        inside = torch.clamp(flat, min=self._first_centre, max=self._last_centre)
        offset = flat - inside
        length = torch.sqrt((offset * offset).sum(-1) + 1e-12)  # _safe_norm
        cell = ((inside - self._first_centre) / self.voxel_size).floor_()
        cell = torch.clamp(cell, min=self._zero_cell, max=self._last_cell)
        index = (cell.to(self._cell_strides.dtype) @ self._cell_strides).long()
        bound = self.cell_minimum().index_select(0, index) + (length - 1e-6)
        return inside, offset, length, bound

    def value_and_slope(
        self, flat: Tensor, inside: Tensor, offset: Tensor, length: Tensor, slope: bool
    ) -> tuple[Tensor, Tensor | None]:
        """Distance (P,) at points (P, 3) given their bounded() parts and, with `slope`, its
        gradient (P, 3) as autograd takes it of __call__ with gradient="smooth"."""
        grid = (inside - self._first_centre) * self._to_grid - 1.0
        value = _sample(self._values, grid)[:, 0] + (length - 1e-6)
        if not slope:
            return value, None
        within = (flat >= self._first_centre) & (flat <= self._last_centre)  # clamp passes these
        return value, _sample(self._gradients, grid) * within + offset / length[:, None]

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
