"""The Panda's meshes in the scene: the arm as it stands and the ghost arm of a preview, both
from pybullet_data's URDF.

The arm is drawn light: each visual mesh flat in its own colour (the URDF's meshes sample one
1024² texture atlas in regions of nearly one colour) and, above DECIMATE_ABOVE triangles,
decimated to a quarter of them, within 2 mm of the original surface. A browser without a GPU draws
every frame on the CPU, at a cost that grows with the triangles and the texture lookups drawn, and
a preview reaches the page only with a frame."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import trimesh
import viser
import yourdfpy
from trimesh.visual import ColorVisuals, TextureVisuals
from trimesh.visual.color import uv_to_color
from trimesh.visual.material import PBRMaterial
from viser.extras import ViserUrdf

DECIMATE_ABOVE = 1000  # triangles; smaller meshes (the fingers, screws, caps) are kept whole
DECIMATE_TO = 4  # a decimated mesh keeps 1/DECIMATE_TO of its triangles
# The meshes are open surfaces: weighted this much, their rims stay where they are (at weight 1 a
# flange of link 6 collapsed by 34 mm).
RIM_WEIGHT = 1000.0


def panda_urdf(collision: bool = False) -> yourdfpy.URDF:
    """pybullet_data's Panda with its visual meshes, or only its (coarse) collision meshes."""
    import pybullet_data

    root = Path(pybullet_data.getDataPath()) / "franka_panda"

    def handler(fname: str) -> str:
        return str(root / fname.removeprefix("package://"))

    return yourdfpy.URDF.load(
        str(root / "panda.urdf"),
        filename_handler=handler,
        load_meshes=not collision,
        build_scene_graph=True,
        load_collision_meshes=collision,
        build_collision_scene_graph=collision,
    )


def flat_and_decimated(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """`mesh` in one colour, the mean of its colours at its vertices (its texture's at their uvs),
    with no texture; above DECIMATE_ABOVE triangles decimated (quadric error) to 1/DECIMATE_TO."""
    from studio.perception.open3d_import import o3d

    visual = mesh.visual
    colours = np.full((1, 4), 255.0)  # white where there is nothing to sample
    if isinstance(visual, TextureVisuals):
        image = getattr(visual.material, "image", None)
        if visual.uv is not None and image is not None:
            colours = uv_to_color(visual.uv, image)
    elif isinstance(visual, ColorVisuals):
        colours = visual.vertex_colors
    colour = np.asarray(colours, dtype=np.float64).mean(axis=0)
    # Vertices split at texture seams are merged, so that the decimation sees one surface.
    merged = trimesh.Trimesh(mesh.vertices, mesh.faces, process=True)
    vertices, faces = np.asarray(merged.vertices), np.asarray(merged.faces)
    if len(faces) > DECIMATE_ABOVE:
        simple = o3d.geometry.TriangleMesh(
            o3d.utility.Vector3dVector(vertices), o3d.utility.Vector3iVector(faces)
        ).simplify_quadric_decimation(len(faces) // DECIMATE_TO, boundary_weight=RIM_WEIGHT)
        vertices, faces = np.asarray(simple.vertices), np.asarray(simple.triangles)
    material = PBRMaterial(
        baseColorFactor=np.round(colour).astype(np.uint8), metallicFactor=0.0, roughnessFactor=0.6
    )
    flat = TextureVisuals(material=material)
    return trimesh.Trimesh(vertices, faces, visual=flat, process=False)


@functools.cache
def light_panda_urdf() -> yourdfpy.URDF:
    """panda_urdf() with every visual mesh flat_and_decimated; built once a process (~2 s), and
    only read after (ViserUrdf copies each mesh it adds)."""
    urdf = panda_urdf()
    geometry = urdf.scene.geometry
    for name in list(geometry):
        geometry[name] = flat_and_decimated(geometry[name])
    return urdf


def arm_meshes(server: viser.ViserServer) -> tuple[ViserUrdf, ViserUrdf]:
    """The arm (its light visual meshes, at /robot) and the translucent ghost arm (at /ghost)."""
    robot = ViserUrdf(server, light_panda_urdf(), root_node_name="/robot")
    # The ghost is drawn with the URDF's collision meshes: with two visual Panda meshes a
    # software-WebGL browser drew 0.85 frames a second (27 with one), with these 15.
    ghost = ViserUrdf(
        server,
        panda_urdf(collision=True),
        root_node_name="/ghost",
        collision_mesh_color_override=(0.6, 0.7, 1.0, 0.35),
        load_meshes=False,
        load_collision_meshes=True,
    )
    return robot, ghost
