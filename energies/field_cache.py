"""Reusing a voxel distance field while its cloud is unchanged.

A field depends on its cloud only through the occupancy grid (energies.field.occupancy), and the
distance transform is what costs (tens of ms at 2 cm, hundreds at 1 cm). A FieldCache keeps the
last field with the cloud and the occupancy it came from: the same cloud (equal arrays) returns it
at once; a different cloud with the same occupancy (points moved within their voxels) returns it
after the occupancy test; anything else (other bounds, voxel size, gradient mode, dtype, device, or
a changed occupancy) rebuilds. What it returns is always the field a fresh build would give.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
import torch
from torch import Tensor

from energies.config import GuidanceConfig, build_field
from energies.field import UnionField, VoxelDistanceField, occupancy


class FieldCache:
    """The last voxel field, rebuilt only when its cloud's occupancy or its settings change.

    `builds` counts the distance transforms run and `reuses` the calls answered without one."""

    def __init__(self) -> None:
        self._settings: tuple | None = None
        self._cloud: np.ndarray | None = None
        self._occupied: np.ndarray | None = None
        self._field: VoxelDistanceField | None = None
        self.builds = 0
        self.reuses = 0

    def field(
        self,
        points: np.ndarray | Tensor,
        lower: Sequence[float],
        upper: Sequence[float],
        voxel_size: float,
        gradient: Literal["smooth", "exact"] = "smooth",
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> VoxelDistanceField:
        """VoxelDistanceField.from_points(points, ...), reused while nothing it reads changed."""
        cloud = points.detach().cpu().numpy() if isinstance(points, Tensor) else np.asarray(points)
        settings = (
            tuple(float(v) for v in lower),
            tuple(float(v) for v in upper),
            float(voxel_size),
            gradient,
            dtype,
            torch.device(device),
        )
        if self._field is not None and settings == self._settings:
            if self._cloud is not None and np.array_equal(cloud, self._cloud):
                self.reuses += 1
                return self._field
            occupied = occupancy(cloud, lower, upper, voxel_size)
            if self._occupied is not None and np.array_equal(occupied, self._occupied):
                self._cloud = cloud.copy()
                self.reuses += 1
                return self._field
        else:
            occupied = occupancy(cloud, lower, upper, voxel_size)
        field = VoxelDistanceField.from_occupancy(
            occupied, lower, voxel_size, gradient, dtype, device
        )
        self._settings, self._cloud, self._occupied, self._field = (
            settings,
            cloud.copy(),
            occupied,
            field,
        )
        self.builds += 1
        return field

    @property
    def occupied(self) -> np.ndarray | None:
        """The occupancy grid of the last cloud asked for (None before any)."""
        return self._occupied

    def build(
        self,
        config: GuidanceConfig,
        cloud: np.ndarray | Tensor | None,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ) -> UnionField:
        """energies.config.build_field(config, cloud, dtype, device), its voxel field reused."""
        return build_field(config, cloud, dtype, device, voxel_field=self.field)
