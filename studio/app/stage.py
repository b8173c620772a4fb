"""The studio's world and what the scene shows of it: the session's scene loaded into a PyBullet
World (or an uploaded cloud's voxel world), its cloud as captured (or uploaded), the arm as it
stands, the contacts of an execution, and the field's point sets split from the cloud.

The world is the worker's: every method here runs on the worker thread (studio.app.worker), except
draw_field_points, which redraws the last split.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import viser
from viser.extras import ViserUrdf

from studio.app.cloud_world import cloud_world
from studio.app.clouds import LoadedCloud
from studio.app.field_points import FieldPoints, draw_field_points, split_cloud
from studio.app.scene_panel import ScenePanel
from studio.app.state import Session
from studio.app.store import SessionStore
from studio.control.planner import HOLD_OPENING
from studio.perception.cloud import scene_cloud
from studio.perception.perceive import field_floor
from studio.sim.scene import load_named
from studio.sim.world import World


class Stage:
    def __init__(
        self,
        scene: viser.SceneApi,
        urdf: ViserUrdf,
        panel: ScenePanel,
        store: SessionStore,
        user_cloud: LoadedCloud | None,
    ) -> None:
        """`urdf`: the arm's mesh; `panel`: the Scene folder, which shows the cloud's counts, the
        objects and whether the field's points are drawn; `user_cloud`: an uploaded cloud."""
        self.scene, self.urdf, self.panel, self.store = scene, urdf, panel, store
        self.user_cloud = user_cloud
        self.world: World | None = None  # owned by the worker thread
        self.cloud = np.zeros((0, 3), np.float32)
        self.field_cloud = self.cloud  # the cloud above the table top, what the field is built from
        self.field_view: FieldPoints | None = None  # its repulsive / neutral / attractive split
        self.cloud_ids: np.ndarray | None = None

    def load(self) -> None:
        """The session's scene in its start state; with an uploaded cloud, its table and robot
        only, and the cloud rebuilt as voxel boxes (studio.app.cloud_world)."""
        s = self.store.session
        if self.world is not None:
            self.world.close()
        self.world = None  # a failed load leaves no closed world behind
        scene = load_named(s.scene, s.scene_seed)
        if self.user_cloud is None:
            self.world = World(scene)
        else:
            self.world = cloud_world(scene, self.user_cloud.points)

    def show(self) -> None:
        """The loaded world captured and shown: its cloud, the arm, its objects, no contacts."""
        assert self.world is not None
        self.capture()
        self.show_robot()
        objects = tuple(o.name for o in self.world.scene.objects)
        self.panel.list_objects(objects, self.store.session.task_relevant)
        self.scene.add_point_cloud("/contacts", np.zeros((0, 3)), (255, 0, 0), point_size=0.02)

    def capture(self) -> None:
        assert self.world is not None
        if self.user_cloud is not None:
            loaded = self.user_cloud
            self.cloud, self.cloud_ids = loaded.points, None
            shown, colours, count = (
                loaded.display_points,
                loaded.display_colours,
                loaded.original_count,
            )
        else:
            removed = [n for n in self.store.session.task_relevant if n in self.world.bodies]
            captured = scene_cloud(self.world, 0.01, remove=removed)
            self.cloud, self.cloud_ids = captured.points, captured.body_ids
            shown, colours, count = captured.points, captured.colours, len(captured)
        self.scene.add_point_cloud("/cloud", shown, colours, point_size=0.006)
        self.panel.show_cloud(count, len(shown), len(self.cloud))

    def show_robot(self) -> None:
        assert self.world is not None
        q, finger = self.world.joint_state()
        self.show_arm(np.concatenate([q, [finger]]))

    def show_arm(self, configuration: np.ndarray) -> None:
        """The arm at `configuration`: 7 joints and the finger opening, (8,)."""
        self.urdf.update_cfg(configuration)

    def show_contacts(self, contacts: list[Any]) -> None:
        if contacts:
            markers = np.array([ct.position for ct in contacts])
            self.scene.add_point_cloud("/contacts", markers, (255, 0, 0), point_size=0.02)

    def field_points(self, session: Session) -> np.ndarray:
        """The cloud the field is built from, as eval's planner makes it: the table top left to
        the support term, and the neutral points (around the hand, and within the target border
        of each attractor) taken out. Clicks and the view keep every point."""
        assert self.world is not None
        targets = [np.asarray(a.position) for a in session.attractors]
        self.field_view = split_cloud(
            self.cloud,
            field_floor(self.world),
            self.world.ee_pose()[0],
            self.world.joint_state()[1] < HOLD_OPENING,
            session.neutral,
            targets,
        )
        self.draw_field_points()
        self.field_cloud = self.field_view.repulsive
        return self.field_cloud

    def draw_field_points(self) -> None:
        session = self.store.session
        targets = [np.asarray(a.position) for a in session.attractors]
        visible = bool(self.panel.show_field_points.value)
        draw_field_points(self.scene, self.field_view, targets, session.freeze, visible)

    def close(self) -> None:
        if self.world is not None:
            self.world.close()
