"""The light arm the studio draws: the URDF's surface within 2 mm, under a third of its triangles,
and each mesh in the colour its texture gives it."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from PIL import Image
from trimesh.visual import TextureVisuals
from trimesh.visual.material import PBRMaterial

from studio.app.panda import DECIMATE_ABOVE, flat_and_decimated, light_panda_urdf, panda_urdf


@pytest.fixture(scope="module")
def arms() -> tuple[dict[str, trimesh.Trimesh], dict[str, trimesh.Trimesh]]:
    return panda_urdf().scene.geometry, light_panda_urdf().scene.geometry


def test_the_light_arm_keeps_the_surface_within_2_mm_both_ways(arms) -> None:
    full, light = arms
    assert set(light) == set(full)
    for name, mesh in full.items():
        drawn = light[name]
        _, off_surface, _ = trimesh.proximity.closest_point(mesh, drawn.vertices)
        _, missed, _ = trimesh.proximity.closest_point(drawn, mesh.vertices[::3])
        assert off_surface.max() < 2e-3, name
        assert missed.max() < 2e-3, name  # no feature of the arm decimated away


def test_the_light_arm_draws_a_third_of_the_triangles_with_no_texture(arms) -> None:
    full, light = arms
    assert sum(len(m.faces) for m in light.values()) < sum(len(m.faces) for m in full.values()) / 3
    for name, mesh in light.items():
        assert isinstance(mesh.visual, TextureVisuals), name
        assert isinstance(mesh.visual.material, PBRMaterial), name
        assert mesh.visual.material.baseColorTexture is None, name
        if len(full[name].faces) <= DECIMATE_ABOVE:
            assert len(mesh.faces) == len(full[name].faces), name


def test_a_textured_mesh_takes_the_mean_colour_its_uvs_sample() -> None:
    # Left half red, right half blue; three vertices on the red side and one on the blue.
    image = np.zeros((8, 8, 3), dtype=np.uint8)
    image[:, :4] = (255, 0, 0)
    image[:, 4:] = (0, 0, 255)
    vertices = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], dtype=float)
    faces = np.array([[0, 1, 2], [0, 1, 3], [0, 2, 3], [1, 2, 3]])
    uv = np.array([[0.1, 0.5], [0.2, 0.5], [0.3, 0.5], [0.9, 0.5]])
    visual = TextureVisuals(uv=uv, image=Image.fromarray(image))
    flat = flat_and_decimated(trimesh.Trimesh(vertices, faces, visual=visual, process=False))
    assert isinstance(flat.visual, TextureVisuals)
    assert isinstance(flat.visual.material, PBRMaterial)
    np.testing.assert_array_equal(flat.visual.material.baseColorFactor, [191, 0, 64, 255])
    assert len(flat.faces) == 4  # under DECIMATE_ABOVE: kept whole
