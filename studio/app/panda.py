"""The Panda's meshes in the scene: the arm as it stands and the ghost arm of a preview, both
from pybullet_data's URDF."""

from __future__ import annotations

from pathlib import Path

import viser
import yourdfpy
from viser.extras import ViserUrdf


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


def arm_meshes(server: viser.ViserServer) -> tuple[ViserUrdf, ViserUrdf]:
    """The arm (its visual meshes, at /robot) and the translucent ghost arm (at /ghost)."""
    robot = ViserUrdf(server, panda_urdf(), root_node_name="/robot")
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
