"""A world's visual geometry as meshes: one Part per (body, link), in the link's own frame.

Read from PyBullet's visual shapes (pb.getVisualShapeData): boxes, spheres, cylinders, capsules
and planes become triangle meshes, mesh files (the Panda's .obj links) are read with trimesh, each
triangle coloured as TinyRenderer colours it (the texel at the face's centre times the visual's
rgba, kept a byte). Parts are cached by the shapes they are built from, so a process reads each
mesh file once. PyBullet's quaternions are xyzw.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import cast

import numpy as np
import pybullet as pb
import trimesh
from trimesh.visual.color import uv_to_color

from studio.sim.world import World

CYLINDER_SECTIONS = 64  # facets of a cylinder or capsule: 0.05 mm inside a 3 cm radius
SPHERE_SUBDIVISIONS = 3  # icosphere: under 1 mm inside a 3 cm sphere
PLANE_HALF_EXTENT = 50.0  # metres: a PyBullet plane is infinite


@dataclass(frozen=True)
class Part:
    """One link's visual geometry in its own frame, with a base colour per triangle."""

    vertices: np.ndarray  # (V, 3) float32, link frame
    faces: np.ndarray  # (F, 3) uint32
    face_rgb: np.ndarray  # (F, 3) float32 0-255: the texel times the visual's rgba, as bytes
    corners: np.ndarray  # (8, 3) of its bounding box, link frame
    radius: float  # of a sphere about the link frame's origin holding every vertex
    # Where TinyRenderer's normal is the direction from the shape's centre (its cylinders and
    # spheres, built as convex hulls with normalised vertex positions as normals): that centre
    # per triangle, link frame, NaN for the triangles with their own (flat) normal.
    face_centre: np.ndarray  # (F, 3) float32


def pose_matrix(position: tuple[float, ...], xyzw: tuple[float, ...]) -> np.ndarray:
    """(4, 4) from a PyBullet position and xyzw quaternion."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(pb.getMatrixFromQuaternion(xyzw)).reshape(3, 3)
    T[:3, 3] = position
    return T


def _primitive(kind: int, dims) -> trimesh.Trimesh:
    if kind == pb.GEOM_BOX:  # dims: edge lengths
        return trimesh.creation.box(extents=dims[:3])
    if kind == pb.GEOM_SPHERE:  # dims: radius
        return trimesh.creation.icosphere(SPHERE_SUBDIVISIONS, radius=dims[0])
    if kind == pb.GEOM_CYLINDER:  # dims: length, radius; the axis is local z
        return trimesh.creation.cylinder(dims[1], dims[0], sections=CYLINDER_SECTIONS)
    if kind == pb.GEOM_CAPSULE:
        return trimesh.creation.capsule(dims[0], dims[1], count=[CYLINDER_SECTIONS] * 2)
    if kind == pb.GEOM_PLANE:  # dims: the normal; a large square through the origin
        square = PLANE_HALF_EXTENT * np.array([[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]])
        plane = trimesh.Trimesh(square, [[0, 1, 2], [0, 2, 3]], process=False)
        plane.apply_transform(trimesh.geometry.align_vectors([0.0, 0.0, 1.0], dims[:3]))
        return plane
    raise ValueError(f"no ray-cast mesh for PyBullet geometry type {kind}")


_MESH_FILES: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}


def _mesh_file(path: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (V, 3), faces (F, 3) and per-face texel (F, 3) 0-255 of a mesh file (cached)."""
    if path not in _MESH_FILES:
        mesh = cast(trimesh.Trimesh, trimesh.load(path, force="mesh"))
        texel = np.full((len(mesh.faces), 3), 255.0)
        uv = getattr(mesh.visual, "uv", None)
        image = getattr(getattr(mesh.visual, "material", None), "image", None)
        if uv is not None and image is not None and len(uv) == len(mesh.vertices):
            # TinyRenderer samples the texture per pixel; here once, at each face's centre.
            texel = uv_to_color(uv[mesh.faces].mean(axis=1), image)[:, :3]
        _MESH_FILES[path] = (np.asarray(mesh.vertices), np.asarray(mesh.faces), texel)
    return _MESH_FILES[path]


def _shape_mesh(shape: tuple) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """One entry of pb.getVisualShapeData: vertices in its link's frame, faces, face colours and
    face centres (Part.face_centre)."""
    kind, dims, filename, position, xyzw, rgba = shape[2:8]
    if kind == pb.GEOM_MESH:
        vertices, faces, texel = _mesh_file(filename.decode())
        vertices = vertices * np.asarray(dims[:3])
    else:
        mesh = _primitive(kind, dims)
        vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        texel = np.full((len(faces), 3), 255.0)
    T = pose_matrix(position, xyzw)
    face_rgb = np.floor(texel * np.asarray(rgba[:3]))  # a byte texel times a float, kept a byte
    round_ = kind in (pb.GEOM_CYLINDER, pb.GEOM_SPHERE)
    centre = np.broadcast_to(T[:3, 3] if round_ else np.full(3, np.nan), (len(faces), 3))
    return vertices @ T[:3, :3].T + T[:3, 3], faces, face_rgb, centre


_PARTS: dict[tuple, Part] = {}  # by the visual shapes they are built from, across worlds


def _shape_key(shape: tuple) -> tuple:
    return tuple(shape[2:8])  # kind, dims, file, local position, orientation, rgba


def _part(shapes: list[tuple]) -> Part:
    key = tuple(_shape_key(s) for s in shapes)
    if key in _PARTS:
        return _PARTS[key]
    meshes = [_shape_mesh(s) for s in shapes]
    offsets = np.cumsum([0] + [len(m[0]) for m in meshes[:-1]])
    vertices = np.concatenate([m[0] for m in meshes]).astype(np.float32)
    faces = np.concatenate([m[1] + o for m, o in zip(meshes, offsets, strict=True)])
    low, high = vertices.min(axis=0), vertices.max(axis=0)
    unit_cube = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], float)
    part = Part(
        vertices=vertices,
        faces=faces.astype(np.uint32),
        face_rgb=np.concatenate([m[2] for m in meshes]).astype(np.float32),
        corners=low + unit_cube * (high - low),
        radius=float(np.linalg.norm(vertices, axis=1).max()),
        face_centre=np.concatenate([m[3] for m in meshes]).astype(np.float32),
    )
    _PARTS[key] = part
    return part


def world_parts(world: World) -> tuple[list[tuple[int, int]], list[Part], list[tuple]]:
    """Every (body, link) of the world with visible visual shapes: ids, parts, and a key per part
    of its geometry alone (not its colours), under which a scene of it may be kept."""
    c = world.client
    grouped: dict[tuple[int, int], list[tuple]] = {}
    for i in range(pb.getNumBodies(physicsClientId=c)):
        body = pb.getBodyUniqueId(i, physicsClientId=c)
        for shape in pb.getVisualShapeData(body, physicsClientId=c):
            if shape[7][3] == 0.0:
                continue  # TinyRenderer skips visuals with alpha 0
            if shape[2] == pb.GEOM_MESH and not shape[4]:
                # A body with no visual shape (add_static_mesh) reports its collision mesh here,
                # without a file; TinyRenderer draws nothing for it (measured), nor do we.
                continue
            grouped.setdefault((body, shape[1]), []).append(shape)
    ids = list(grouped)
    keys = [tuple(_shape_key(s)[:5] for s in grouped[i]) for i in ids]  # less the rgba
    return ids, [_part(grouped[i]) for i in ids], keys
