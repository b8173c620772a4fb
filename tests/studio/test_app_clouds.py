"""The studio's clouds and the field built from them (uploaded clouds, the barrier shell, the
field's points) on a real viser server (port 0), no browser."""

from __future__ import annotations

import numpy as np
import pytest
from studio_fixtures import until

from studio.app.clouds import prepare_cloud
from studio.perception.cloud import Cloud


def test_uploaded_cloud_builds_a_static_world_that_detects_contact(app):
    wall = np.random.default_rng(3).uniform([0.45, -0.1, 0.0], [0.55, 0.1, 0.7], (4000, 3))
    app.set_cloud(prepare_cloud(Cloud(wall.astype(np.float32), np.zeros((4000, 3), np.uint8)), "w"))
    assert app.worker.wait_idle(60)
    assert "cloud" in app.world.static and app.world.scene.objects == ()
    q = app.world.joint_state()[0]
    touched = []
    for k in range(40):  # sweep the arm forward into the wall
        action = np.concatenate([q + np.array([0, 0.02 * k, 0, 0.02 * k, 0, 0, 0]), [0.04]])
        touched += [c.body for c in app.world.apply(action).contacts]
    assert "cloud" in touched
    app.switch_scene("tabletop", 0)  # back to the scene's own world
    assert app.worker.wait_idle(60)
    assert "cloud" not in app.world.static


def test_barrier_shell_lies_at_distance_d_from_the_cloud(app):
    from scipy.spatial import cKDTree

    app.set_knob("barrier", 0.1)
    assert app.worker.wait_idle(60)
    mesh = app.shell_mesh()
    assert mesh is not None and len(mesh.centres) > 100
    shell = mesh.centres
    repellers = app.session.repellers
    if repellers:  # keep the faces whose nearest obstacle is the cloud
        centres = np.array([r.centre for r in repellers])
        radii = np.array([r.radius for r in repellers])
        gap = np.linalg.norm(shell[:, None] - centres[None], axis=-1) - radii[None]
        shell = shell[gap.min(1) > 0.12]
    distance, _ = cKDTree(app.field_cloud).query(shell)  # independent of the voxel field
    assert np.percentile(np.abs(distance - 0.1), 95) < 0.03
    app.scene_panel.show_shell.value = True  # shown: a translucent mesh in the scene
    assert app.worker.wait_idle(60)
    shown = app.server.scene.get_handle_by_name("/shell")
    assert shown is not None and shown.opacity is not None and shown.opacity < 1
    app.scene_panel.show_shell.value = False
    assert app.worker.wait_idle(60)
    assert app.server.scene.get_handle_by_name("/shell") is None


def test_a_cloud_in_the_drawer_scene_keeps_previews_running(app):
    app.switch_scene("drawer", 0)
    assert app.worker.wait_idle(120) and app.worker.last_error is None
    wall = np.random.default_rng(4).uniform([0.6, -0.3, 0.0], [0.7, 0.3, 0.5], (3000, 3))
    before = app.previews
    app.set_cloud(prepare_cloud(Cloud(wall.astype(np.float32), np.zeros((3000, 3), np.uint8)), "w"))
    assert app.worker.wait_idle(120)
    assert app.worker.last_error is None  # it used to be KeyError: 'cabinet'
    assert "cabinet" not in app.world.bodies and app.previews > before
    app.set_knob("barrier", 0.12)  # and the next slider change still previews
    assert app.worker.wait_idle(60) and app.previews > before + 1
    app.switch_scene("tabletop", 0)
    assert app.worker.wait_idle(120) and app.worker.last_error is None


def test_the_field_leaves_the_table_and_the_neutral_points_out_as_eval_does(app):
    """The table top is the support term's plane, not part of the field; cloud points within the
    target border of an attractor and around the hand do not repel; clicks keep every point."""
    from studio.perception.perceive import field_floor

    floor = field_floor(app.world)
    assert (app.cloud[:, 2] < floor).sum() > 1000  # the captured table is still in the view
    assert any(t.kind == "support" for t in app.session.guidance_config().terms)
    cube = app.world.object_position(app.world.scene.task.target)
    name = app.fields.add_attractor(tuple(cube))
    assert app.worker.wait_idle(60)
    field = app.field_cloud
    assert len(field) > 0 and field[:, 2].min() >= floor
    border = app.session.neutral.target_border
    assert border > 0
    assert np.linalg.norm(field - cube, axis=1).min() > border
    near = np.linalg.norm(app.cloud - cube, axis=1) < border
    assert (near & (app.cloud[:, 2] >= floor)).sum() > 10  # the cube's own points were there
    hand = app.world.ee_pose()[0]
    assert np.linalg.norm(field - hand, axis=1).min() > app.session.neutral.gripper_open
    app.fields.delete_field(name)
    assert app.worker.wait_idle(60)


def test_repulsive_neutral_and_attractive_points_and_the_zones_on_demand(app):
    """The reference viewer's colours: the three sets partition the cloud above the table, the
    repulsive one is what the field is built from, the hand's set lies in its clearance sphere."""
    from studio.app.field_points import ATTRACTIVE, NEUTRAL, REPULSIVE
    from studio.perception.perceive import field_floor

    scene = app.server.scene
    cube = app.world.object_position(app.world.scene.task.target)
    name = app.fields.add_attractor(tuple(cube))
    assert app.worker.wait_idle(60)
    assert scene.get_handle_by_name("/field/repulsive") is None  # off by default
    app.scene_panel.show_field_points.value = True
    until(lambda: scene.get_handle_by_name("/field/repulsive") is not None)
    view = app.field_view
    above = (app.cloud[:, 2] >= field_floor(app.world)).sum()
    assert len(view.repulsive) + len(view.neutral) + len(view.attractive) == above
    assert np.array_equal(view.repulsive, app.field_cloud)
    assert len(view.attractive) > 10  # the cube's own points
    assert np.linalg.norm(view.attractive - cube, axis=1).max() <= app.session.neutral.target_border
    if len(view.neutral):
        assert np.linalg.norm(view.neutral - view.hand, axis=1).max() <= view.hand_radius
    for node, colour, points in (
        ("repulsive", REPULSIVE, view.repulsive),
        ("neutral", NEUTRAL, view.neutral),
        ("attractive", ATTRACTIVE, view.attractive),
    ):
        handle = scene.get_handle_by_name(f"/field/{node}")
        assert handle is not None and len(handle.points) == len(points)
        assert tuple(np.asarray(handle.colors).reshape(-1, 3)[0]) == colour
    sphere = scene.get_handle_by_name("/field/clearance")
    assert sphere is not None and sphere.radius == pytest.approx(view.hand_radius)
    app.scene_panel.show_field_points.value = False
    until(lambda: scene.get_handle_by_name("/field/repulsive") is None)
    app.fields.delete_field(name)
    assert app.worker.wait_idle(60)


def test_task_relevant_object_can_be_unmarked_and_resets_on_a_scene_switch(app):
    app.switch_scene("tabletop", 0)
    assert app.worker.wait_idle(120)
    cube = app.world.bodies["red_cube"]
    assert cube in app.cloud_ids and "(none)" in app.scene_panel.relevant_dropdown.options
    app.scene_panel.relevant_dropdown.value = "red_cube"
    assert app.worker.wait_idle(60)
    assert app.session.task_relevant == ("red_cube",) and cube not in app.cloud_ids
    app.scene_panel.relevant_dropdown.value = "(none)"  # unmarked: its points are obstacles again
    assert app.worker.wait_idle(60)
    assert app.session.task_relevant == () and cube in app.cloud_ids
    app.scene_panel.relevant_dropdown.value = "red_cube"
    assert app.worker.wait_idle(60)
    app.switch_scene("single_pick", 0)  # also has a red_cube: the old mark must not stay
    assert app.worker.wait_idle(120)
    assert app.session.task_relevant == () and app.scene_panel.relevant_dropdown.value == "(none)"
    assert app.world.bodies["red_cube"] in app.cloud_ids
    app.switch_scene("tabletop", 0)
    assert app.worker.wait_idle(120)
