"""RGB-D rendering of a scene's cameras, by one of two renderers that make the same RGBDFrame.

"raycast" (the default: studio.perception.raycast, open3d ray casting of the world's meshes, built
once per world) and "tiny" (PyBullet's TinyRenderer, CPU rasterisation of everything on every
call, studio.perception.cameras). `omniguide bench perception` compares them: speed, fused clouds
and the colour grounding's target. Both renderers read the camera model in cameras.py; only this
module knows both, so neither imports the other. The ray caster is imported on first use:
open3d takes a while to load, and a TinyRenderer run needs none of it.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal, get_args

import numpy as np

from studio.perception.cameras import RGBDFrame, render_tiny
from studio.sim.scene import Camera
from studio.sim.world import World

Renderer = Literal["raycast", "tiny"]
RENDERERS: tuple[Renderer, ...] = get_args(Renderer)
# Ray-cast images are several times faster for the same fused cloud (within a voxel) and the same
# colour-grounded target (`omniguide bench perception`; docs/calibration.md).
DEFAULT_RENDERER: Renderer = "raycast"


def check_renderer(renderer: str) -> Renderer:
    if renderer not in RENDERERS:
        raise ValueError(f"renderer must be one of {RENDERERS}, got {renderer!r}")
    return renderer  # type: ignore[return-value]


def render(world: World, camera: Camera, renderer: Renderer = DEFAULT_RENDERER) -> RGBDFrame:
    """Renders one camera with `renderer` (both CPU and deterministic)."""
    if check_renderer(renderer) == "raycast":
        from studio.perception.raycast import raycaster

        return raycaster(world).render(camera)
    return render_tiny(world, camera)


def render_all(
    world: World,
    renderer: Renderer = DEFAULT_RENDERER,
    robot_mask: bool = False,
    robot_where: Callable[[RGBDFrame, np.ndarray], np.ndarray] | None = None,
) -> list[RGBDFrame]:
    """Renders every camera of the world's scene, in the scene's order.

    robot_mask: the robot's pixels are wanted for its mask only (to take it out), so the ray
    caster may leave them without depth and colour, and, given `robot_where`, look for the
    robot only where that says it matters (Raycaster.render_cameras); TinyRenderer draws the
    robot whole either way.
    """
    if check_renderer(renderer) == "raycast":
        from studio.perception.raycast import raycaster

        return raycaster(world).render_cameras(
            list(world.scene.cameras), robot_mask=robot_mask, robot_where=robot_where
        )
    return [render_tiny(world, camera) for camera in world.scene.cameras]
