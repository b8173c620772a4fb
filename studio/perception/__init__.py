"""Perception: RGB-D rendering of scene cameras, fused point clouds, lifting, scale, .ply files."""

from studio.perception.cameras import (
    RGBDFrame,
    extrinsics,
    intrinsics,
    metric_depth,
    project,
    projection_matrix,
    render_tiny,
    view_matrix,
)
from studio.perception.capture import capture
from studio.perception.cloud import (
    Cloud,
    Region,
    camera_points,
    crop,
    frame_cloud,
    fuse,
    remove_bodies,
    remove_regions,
    scene_cloud,
    voxel_down_sample,
)
from studio.perception.lifting import apply_scale, lift_depth, lift_pixel, metric_scale
from studio.perception.ply import PlyError, read_ply, write_ply
from studio.perception.rendering import (
    DEFAULT_RENDERER,
    RENDERERS,
    Renderer,
    render,
    render_all,
)

__all__ = [
    "DEFAULT_RENDERER",
    "RENDERERS",
    "Cloud",
    "PlyError",
    "RGBDFrame",
    "Region",
    "Renderer",
    "apply_scale",
    "camera_points",
    "capture",
    "crop",
    "extrinsics",
    "frame_cloud",
    "fuse",
    "intrinsics",
    "lift_depth",
    "lift_pixel",
    "metric_depth",
    "metric_scale",
    "project",
    "projection_matrix",
    "read_ply",
    "remove_bodies",
    "remove_regions",
    "render",
    "render_all",
    "render_tiny",
    "scene_cloud",
    "view_matrix",
    "voxel_down_sample",
    "write_ply",
]
