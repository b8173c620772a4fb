"""Point clouds from RGB-D frames: back-projection, fusion, masking, cropping, voxel down-sampling.

Every point is in the world frame (metres, z up). A Cloud keeps, per point, the PyBullet body id
that the segmentation mask showed (-1 where unknown), so the robot and task objects can be taken
out after fusion; voxel down-sampling keeps bodies apart (one grid per body id) so that no
averaged point mixes two surfaces.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from studio.perception.cameras import RGBDFrame
from studio.perception.open3d_import import o3d
from studio.perception.rendering import DEFAULT_RENDERER, Renderer, render_all
from studio.sim.world import World

UNKNOWN_BODY = -1
SMALL_ID_SPAN = 4096  # body ids spread less than this are counted, not sorted


@dataclass(frozen=True)
class Region:
    """An axis-aligned box in the world frame, lower and upper corners in metres."""

    lower: tuple[float, float, float]
    upper: tuple[float, float, float]

    def __post_init__(self) -> None:
        lo, hi = np.asarray(self.lower, float), np.asarray(self.upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(np.isfinite([lo, hi])):
            raise ValueError(f"a Region needs finite 3-D corners, got {self.lower}, {self.upper}")
        if np.any(hi < lo):
            raise ValueError(f"a Region needs lower <= upper, got {self.lower}, {self.upper}")

    def contains(self, points: np.ndarray) -> np.ndarray:
        """(N,) bool: points (N, 3) inside the box, faces included."""
        p = np.asarray(points)
        inside = np.ones(len(p), dtype=bool)
        for axis in range(3):  # column by column: 20x faster than one (N, 3) test and reduce
            column = p[:, axis]
            inside &= column >= np.float64(self.lower[axis])
            inside &= column <= np.float64(self.upper[axis])
        return inside


@dataclass(frozen=True)
class Cloud:
    """points (N, 3) float32 world frame; colours (N, 3) uint8; body_ids (N,) int32 or None."""

    points: np.ndarray
    colours: np.ndarray
    body_ids: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = len(self.points)
        if self.points.shape != (n, 3) or self.colours.shape != (n, 3):
            raise ValueError(
                f"a Cloud needs points and colours of shape (N, 3), got "
                f"{self.points.shape} and {self.colours.shape}"
            )
        if self.body_ids is not None and self.body_ids.shape != (n,):
            raise ValueError(f"body_ids must have shape ({n},), got {self.body_ids.shape}")

    def __len__(self) -> int:
        return len(self.points)

    def select(self, keep: np.ndarray) -> Cloud:
        """The points where `keep` (N,) bool is true (or at the given indices)."""
        ids = None if self.body_ids is None else self.body_ids[keep]
        return Cloud(self.points[keep], self.colours[keep], ids)

    @staticmethod
    def empty() -> Cloud:
        return Cloud(
            np.zeros((0, 3), np.float32),
            np.zeros((0, 3), np.uint8),
            np.zeros(0, np.int32),
        )


def camera_points(
    depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """Back-projects every pixel of a depth image (H, W) to world points (H, W, 3) float64, or
    with `mask` (H, W) bool only its pixels, to (N, 3) in row-major order.

    `depth` is metric along the optical axis; pixel centres at integer (u, v) (OpenCV).
    """
    h, w = depth.shape
    if mask is None:
        flat = np.arange(h * w)
    else:
        flat = np.flatnonzero(mask)
    points = pixel_points(depth, K, T_world_camera, flat)
    return points.reshape(h, w, 3) if mask is None else points


def _camera_xyz(
    depth: np.ndarray, K: np.ndarray, flat: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Camera-frame x, y, z (N,) float64 of the pixels at row-major indices `flat` (N,)."""
    rows, cols = np.divmod(flat, depth.shape[1])
    z = np.asarray(depth.reshape(-1)[flat], dtype=np.float64)
    x = (cols.astype(np.float64) - K[0, 2]) / K[0, 0] * z
    y = (rows.astype(np.float64) - K[1, 2]) / K[1, 1] * z
    return x, y, z


def _to_world(
    x: np.ndarray, y: np.ndarray, z: np.ndarray, T_world_camera: np.ndarray
) -> np.ndarray:
    """(N, 3) world points of camera-frame coordinates: one (N, 3) @ (3, 3) product."""
    return np.stack([x, y, z], axis=-1) @ T_world_camera[:3, :3].T + T_world_camera[:3, 3]


def pixel_points(
    depth: np.ndarray, K: np.ndarray, T_world_camera: np.ndarray, flat: np.ndarray
) -> np.ndarray:
    """World points (N, 3) float64 of the pixels at row-major indices `flat` (N,) of `depth`.

    Each point's arithmetic is the same whichever pixels are asked for, so a subset's points are
    the same bits as those of the whole image (the per-row product is checked in the tests).
    """
    return _to_world(*_camera_xyz(depth, K, flat), T_world_camera)


# Times the bound in metres (at least 1): far beyond the rounding of a height computed two ways
# and of its float32 copy, which Region.contains tests.
SURELY_OUTSIDE = 1e-6
_SLOPES: dict[tuple, np.ndarray] = {}  # a camera's height slope per pixel: cameras do not move


def _height_slope(shape: tuple[int, ...], K: np.ndarray, T_world_camera: np.ndarray) -> np.ndarray:
    """(H·W,) float64: d(world z)/d(depth) of each pixel, row-major, so that a pixel's world
    height is depth · slope + T[2, 3] (the camera's third row applied to its ray)."""
    row = T_world_camera[2, :3]
    key = (shape, K.tobytes(), row.tobytes())
    if key not in _SLOPES:
        if len(_SLOPES) > 32:
            _SLOPES.clear()
        v, u = np.divmod(np.arange(shape[0] * shape[1]), shape[1])
        x, y = (u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]
        _SLOPES[key] = row[0] * x + row[1] * y + row[2]
    return _SLOPES[key]


def maybe_within(frame: RGBDFrame, flat: np.ndarray | None, within: Region) -> np.ndarray:
    """(N,) bool: whether the points of pixels `flat` (N,) (None: every pixel, row-major) may
    lie inside `within` (False: surely above or below it). Their height is a per-pixel slope
    times the depth, off the back-projection's by rounding only, far less than the
    SURELY_OUTSIDE margin."""
    T = frame.T_world_camera
    slope = _height_slope(frame.depth.shape, frame.K, T)
    depth = frame.depth.reshape(-1)
    if flat is not None:
        depth, slope = np.take(depth, flat), np.take(slope, flat)
    height = depth.astype(np.float64) * slope + T[2, 3]
    low, high = within.lower[2], within.upper[2]
    return (height >= low - SURELY_OUTSIDE * max(1.0, abs(low))) & (
        height <= high + SURELY_OUTSIDE * max(1.0, abs(high))
    )


def frame_cloud(
    frame: RGBDFrame,
    max_depth: float | None = None,
    without: Iterable[int] = (),
    within: Region | None = None,
) -> Cloud:
    """The frame's valid pixels (hit before `far`, and before `max_depth` when given) as a Cloud,
    less those of the bodies `without` (PyBullet ids) and, given `within`, only the points
    inside it (Region.contains on the float32 points)."""
    keep = frame.valid
    if max_depth is not None:
        keep &= frame.depth <= max_depth
    for body in set(without):  # one comparison per body: np.isin's set-up costs more here
        keep &= frame.body_id != body
    if within is not None:
        # The table is most of a view: pixels surely above or below the box are never
        # back-projected.
        keep &= maybe_within(frame, None, within).reshape(keep.shape)
    flat = np.flatnonzero(keep)
    T = frame.T_world_camera
    points = _to_world(*_camera_xyz(frame.depth, frame.K, flat), T).astype(np.float32)
    if within is not None:
        inside = within.contains(points)
        flat, points = flat[inside], points[inside]
    return Cloud(
        points,
        np.take(frame.rgb.reshape(-1, 3), flat, axis=0),  # flat takes: a 2-D mask is slower
        np.take(frame.body_id.reshape(-1), flat).astype(np.int32),
    )


def fuse(clouds: Sequence[Cloud]) -> Cloud:
    """Concatenates clouds; body ids survive only if every cloud has them."""
    if not clouds:
        return Cloud.empty()
    ids = None
    if all(c.body_ids is not None for c in clouds):
        ids = np.concatenate([c.body_ids for c in clouds if c.body_ids is not None])
    return Cloud(
        np.concatenate([c.points for c in clouds]),
        np.concatenate([c.colours for c in clouds]),
        ids,
    )


def remove_bodies(cloud: Cloud, body_ids: Iterable[int]) -> Cloud:
    """The cloud without points whose body id is one of `body_ids` (needs body ids)."""
    if cloud.body_ids is None:
        raise ValueError("this cloud has no body ids; remove by region instead")
    return cloud.select(~np.isin(cloud.body_ids, list(body_ids)))


def remove_regions(cloud: Cloud, regions: Iterable[Region]) -> Cloud:
    """The cloud without points inside any of `regions`."""
    inside = np.zeros(len(cloud), dtype=bool)
    for region in regions:
        inside |= region.contains(cloud.points)
    return cloud.select(~inside)


def crop(cloud: Cloud, bounds: Region) -> Cloud:
    """The points inside `bounds`."""
    return cloud.select(bounds.contains(cloud.points))


def _down_sample(
    points: np.ndarray, colours: np.ndarray, voxel_size: float
) -> tuple[np.ndarray, np.ndarray]:
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(points.astype(np.float64))
    pcd.colors = o3d.utility.Vector3dVector(colours.astype(np.float64) / 255.0)
    down = pcd.voxel_down_sample(voxel_size)
    rgb = np.clip(np.rint(np.asarray(down.colors) * 255.0), 0, 255).astype(np.uint8)
    return np.asarray(down.points).astype(np.float32), rgb


def voxel_down_sample(cloud: Cloud, voxel_size: float) -> Cloud:
    """One point per occupied voxel (open3d: the mean of its points and colours), per body id."""
    if not (np.isfinite(voxel_size) and voxel_size > 0):
        raise ValueError(f"voxel_size must be > 0 metres, got {voxel_size}")
    if len(cloud) == 0:
        return cloud
    ids = cloud.body_ids if cloud.body_ids is not None else np.full(len(cloud), UNKNOWN_BODY)
    low, high = int(ids.min()), int(ids.max())
    if high - low < SMALL_ID_SPAN:  # np.unique's answer, by counting: several times faster
        bodies = np.flatnonzero(np.bincount(ids - low)) + low
    else:
        bodies = np.unique(ids)
    parts = []
    for body in bodies:
        mine = np.flatnonzero(ids == body)  # takes: a boolean mask is several times slower
        points, colours = _down_sample(
            np.take(cloud.points, mine, axis=0), np.take(cloud.colours, mine, axis=0), voxel_size
        )
        parts.append(Cloud(points, colours, np.full(len(points), body, dtype=np.int32)))
    fused = fuse(parts)
    return fused if cloud.body_ids is not None else Cloud(fused.points, fused.colours)


def _body_id(world: World, body: int | str) -> int:
    if isinstance(body, str):
        if body not in world.bodies:
            raise ValueError(f"no body named {body!r}; bodies are {sorted(world.bodies)}")
        return world.bodies[body]
    return int(body)


def scene_cloud(
    world: World,
    voxel_size: float = 0.01,
    remove: Iterable[int | str] = (),
    remove_inside: Iterable[Region] = (),
    bounds: Region | None = None,
    keep_robot: bool = False,
    max_depth: float | None = None,
    frames: Sequence[RGBDFrame] | None = None,
    renderer: Renderer = DEFAULT_RENDERER,
) -> Cloud:
    """Renders every scene camera, fuses, takes out the robot and `remove`, then down-samples.

    `frames`: views already rendered from `world` (render_all), used instead of rendering again;
    else `renderer` renders them.

    `remove` names bodies (keys of `world.bodies`) or gives PyBullet body ids; `remove_inside`
    drops points inside boxes; `bounds` keeps only points inside one box (both hold for the
    down-sampled points too); `voxel_size` 0 keeps every point. `max_depth` (metres along the
    optical axis) drops what lies farther, as `far` always does.
    """
    ids = [_body_id(world, b) for b in remove]
    if not keep_robot:
        ids.append(world.robot)
    regions = list(remove_inside)

    def cut(cloud: Cloud, crop: bool) -> Cloud:  # remove_regions (and crop) in one selection
        keep = np.ones(len(cloud), dtype=bool)
        for region in regions:
            keep &= ~region.contains(cloud.points)
        if crop and bounds is not None:
            keep &= bounds.contains(cloud.points)
        return cloud if keep.all() else cloud.select(keep)

    views = render_all(world, renderer) if frames is None else frames
    # Each view's cloud is already without the bodies `ids` and inside `bounds`.
    cloud = cut(fuse([frame_cloud(f, max_depth, without=ids, within=bounds) for f in views]), False)
    if voxel_size == 0:
        return cloud
    # Cut before down-sampling, so no removed point pulls a voxel's mean, and after it, because
    # the mean of points outside a box can fall inside it (down-sampling keeps the bodies apart).
    return cut(voxel_down_sample(cloud, voxel_size), True)
