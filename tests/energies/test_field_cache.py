"""FieldCache: the distance transform runs again only when the cloud's occupancy or the field's
settings changed, and what it returns is always the field a fresh build gives."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import torch

from energies import VoxelDistanceField
from energies.config import GuidanceConfig, RepellerConfig, build_field
from energies.field_cache import FieldCache

LOWER, UPPER, VOXEL = (0.0, -0.3, 0.0), (0.6, 0.3, 0.4), 0.02


def cloud(seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform((0.2, -0.1, 0.0), (0.4, 0.1, 0.2), (3000, 3)).astype(np.float32)


def queries() -> torch.Tensor:
    return torch.rand(500, 3, generator=torch.Generator().manual_seed(1)) * 0.8 - 0.1


def same_field(a: VoxelDistanceField, b: VoxelDistanceField) -> bool:
    points = queries()
    return bool(torch.equal(a(points), b(points))) and torch.equal(a.distance_grid, b.distance_grid)


def test_an_unchanged_cloud_reuses_the_field_without_a_rebuild():
    cache = FieldCache()
    first = cache.field(cloud(), LOWER, UPPER, VOXEL)
    again = cache.field(cloud().copy(), LOWER, UPPER, VOXEL)  # equal values, another array
    assert again is first and (cache.builds, cache.reuses) == (1, 1)
    assert same_field(again, VoxelDistanceField.from_points(cloud(), LOWER, UPPER, VOXEL))


def test_points_moved_within_their_voxels_keep_the_field_and_it_equals_a_fresh_build():
    points = cloud()
    cache = FieldCache()
    first = cache.field(points, LOWER, UPPER, VOXEL)
    centres = (np.floor((points - LOWER) / VOXEL) + 0.5) * VOXEL + LOWER
    moved = (centres + 0.2 * (points - centres)).astype(np.float32)  # same voxels, new values
    assert not np.array_equal(moved, points)
    again = cache.field(moved, LOWER, UPPER, VOXEL)
    assert again is first and cache.builds == 1
    assert same_field(again, VoxelDistanceField.from_points(moved, LOWER, UPPER, VOXEL))


def test_a_new_occupied_voxel_or_other_settings_rebuild():
    cache = FieldCache()
    first = cache.field(cloud(), LOWER, UPPER, VOXEL)
    grown = np.concatenate([cloud(), np.array([[0.05, 0.2, 0.3]], np.float32)])
    second = cache.field(grown, LOWER, UPPER, VOXEL)
    assert second is not first and cache.builds == 2
    assert same_field(second, VoxelDistanceField.from_points(grown, LOWER, UPPER, VOXEL))
    for changed in (
        {"voxel_size": 0.03},
        {"upper": (0.7, 0.3, 0.4)},
        {"gradient": "exact"},
        {"dtype": torch.float64},
    ):
        settings = {"lower": LOWER, "upper": UPPER, "voxel_size": VOXEL, **changed}
        built = cache.builds
        cache.field(grown, **settings)  # type: ignore[arg-type]
        assert cache.builds == built + 1, changed


def test_build_matches_build_field_and_repellers_do_not_rebuild_the_voxel_field():
    config = GuidanceConfig()
    cache = FieldCache()
    points = queries()
    for repellers in ((), (RepellerConfig("r1", (0.3, 0.0, 0.3), 0.05),)):
        with_repellers = replace(config, repellers=repellers)
        union = cache.build(with_repellers, cloud())
        fresh = build_field(with_repellers, cloud())
        assert torch.equal(union(points), fresh(points))
    assert cache.builds == 1 and cache.reuses == 1
    assert torch.equal(cache.build(config, None)(points), build_field(config, None)(points))
