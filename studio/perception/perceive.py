"""What the guidance sees at a re-plan: a cloud from the scene's cameras and the named target.

Everything here comes from the rendered RGB-D frames, not from the simulator's poses: the fused
cloud (the robot taken out with the segmentation mask, the paper renders the robot to mask it),
and the target the instruction names ("pick up the red cube"): its colour is found in every image,
the masked pixels are lifted to 3-D through the depth, and the box they span gives the target's
centre and the region whose points leave the cloud (so the field does not repel the gripper from
what it must grasp). The segmentation mask is used for the robot only.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field

import numpy as np

from studio.perception.cameras import RGBDFrame, depth_valid
from studio.perception.cloud import Region, maybe_within, pixel_points, scene_cloud
from studio.perception.rendering import DEFAULT_RENDERER, Renderer, render_all
from studio.sim.world import World

# Reference colours of the names an instruction may use, compared in chromaticity (r, g, b)/sum,
# which the renderer's shading scales but hardly shifts.
PALETTE = {
    "red": (0.85, 0.15, 0.15),
    "green": (0.15, 0.7, 0.2),
    "blue": (0.15, 0.3, 0.85),
    "yellow": (0.9, 0.85, 0.1),
}
CHROMA_TOLERANCE = 0.1
MIN_PIXELS = 4  # fewer matching pixels in a view count as not seen there
TARGET_MARGIN = 0.02  # metres around the target's box whose points leave the cloud
TABLE_CLEARANCE = 0.01  # the field starts this far above the table top


def field_floor(world: World) -> float:
    """The height where the obstacle field starts: just above the table top. The table itself is
    the support term's plane, so its barrier can be small where the fingers must reach."""
    return float(world.scene.table_centre[2] + world.scene.table_size[2] / 2.0 + TABLE_CLEARANCE)


@dataclass
class Perception:
    points: np.ndarray  # (N, 3) the obstacle cloud for the field
    target: np.ndarray | None  # (3,) centre of the named object, None if not named or not seen
    target_pixels: int = 0  # how many pixels matched the named colour, all views together
    target_box: tuple[np.ndarray, np.ndarray] | None = None  # lower, upper corners of its pixels
    timings: dict[str, float] = field(default_factory=dict)


def named_colour(instruction: str) -> str | None:
    """The palette colour an instruction names, if any ("pick up the red cube" -> "red")."""
    for word in re.findall(r"[a-z]+", instruction.lower()):
        if word in PALETTE:
            return word
    return None


def colour_close(
    pixels: np.ndarray, colour: str, tolerance: float = CHROMA_TOLERANCE
) -> np.ndarray:
    """(N,) bool: rgb pixels (N, 3) whose chromaticity lies within `tolerance` of the colour's."""
    reference = np.asarray(PALETTE[colour])
    reference = reference / reference.sum()
    # A cheap necessary condition first (one channel within the tolerance, with slack for
    # float32), the exact test in float64 on what passes: most pixels are far from the colour.
    values32 = pixels.astype(np.float32)
    total32 = values32[:, 0] + values32[:, 1] + values32[:, 2]  # exact: sums of bytes
    k = int(np.argmax(reference))
    gap_k = np.abs(values32[:, k] - np.float32(reference[k]) * total32)
    maybe = np.flatnonzero((total32 > 59.5) & (gap_k <= np.float32(tolerance + 1e-3) * total32))
    values = pixels[maybe].astype(np.float64)
    total = values.sum(-1, keepdims=True)
    gap = values / np.maximum(total, 1.0) - reference
    close = np.zeros(len(pixels), dtype=bool)
    close[maybe] = (np.einsum("ij,ij->i", gap, gap) < tolerance**2) & (total[:, 0] > 60)
    return close  # (a total of 60 or less is too dark to tell)


def colour_mask(rgb: np.ndarray, colour: str, tolerance: float = CHROMA_TOLERANCE) -> np.ndarray:
    """(H, W) bool: pixels whose chromaticity lies within `tolerance` of the named colour's."""
    return colour_close(rgb.reshape(-1, 3), colour, tolerance).reshape(rgb.shape[:2])


def target_points(frames: list[RGBDFrame], colour: str, robot: int | None = None) -> np.ndarray:
    """World points (N, 3) of every pixel of the named colour with a valid depth, all views,
    less the pixels of body `robot` (the robot is never the target)."""
    parts = []
    for frame in frames:
        keep = frame.valid  # only the pixels with a depth
        if robot is not None:
            keep &= frame.body_id != robot
        flat = np.flatnonzero(keep)
        flat = flat[colour_close(np.take(frame.rgb.reshape(-1, 3), flat, axis=0), colour)]
        if len(flat) < MIN_PIXELS:
            continue
        parts.append(pixel_points(frame.depth, frame.K, frame.T_world_camera, flat))
    return np.concatenate(parts) if parts else np.zeros((0, 3))


def perceive(
    world: World,
    bounds: Region,
    voxel_size: float,
    instruction: str | None = None,
    renderer: Renderer = DEFAULT_RENDERER,
    frames: list[RGBDFrame] | None = None,
) -> Perception:
    """The obstacle cloud inside `bounds` and, if `instruction` names a colour, the target;
    the scene's cameras are rendered by `renderer` (studio.perception.rendering), or `frames`
    (render_all's, of this world now) are used."""
    start = time.perf_counter()
    colour = named_colour(instruction) if instruction else None
    floor = field_floor(world)
    lower = (bounds.lower[0], bounds.lower[1], max(bounds.lower[2], floor))
    box = Region(lower, bounds.upper)

    def robot_matters(frame: RGBDFrame, flat: np.ndarray) -> np.ndarray:
        """Where hiding a pixel can change the cloud or the target: where what lies behind the
        robot has a depth and may be in the box or is of the named colour."""
        valid = depth_valid(np.take(frame.depth, flat), frame.far)
        wanted = maybe_within(frame, flat, box)
        if colour is not None:
            wanted |= colour_close(np.take(frame.rgb.reshape(-1, 3), flat, axis=0), colour)
        return valid & wanted

    # The robot's pixels only leave the cloud and the target: its mask is all that is needed,
    # and only where it hides something that counts.
    if frames is None:
        frames = render_all(world, renderer, robot_mask=True, robot_where=robot_matters)
    target, target_box, count, regions = None, None, 0, []
    if colour is not None:
        points = target_points(frames, colour, world.robot)
        count = len(points)
        if count >= MIN_PIXELS:
            low, high = np.percentile(points, 2, axis=0), np.percentile(points, 98, axis=0)
            target = (low + high) / 2.0
            target_box = (low, high)
            regions.append(Region(tuple(low - TARGET_MARGIN), tuple(high + TARGET_MARGIN)))
    cloud = scene_cloud(world, voxel_size, remove_inside=regions, bounds=box, frames=frames)
    ms = (time.perf_counter() - start) * 1e3
    return Perception(cloud.points, target, count, target_box, {"perception": ms})
