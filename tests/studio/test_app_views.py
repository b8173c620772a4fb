"""The Views folder wired into the studio (a real viser server on port 0, no browser): each view is
hidden until asked for, and what it draws is the value studio.app.views computes."""

from __future__ import annotations

import numpy as np
import torch
from studio_fixtures import until

from studio.app.views import (
    arrow_points,
    candidate_segments,
    field_slice,
    ghost_sphere_view,
    total_gradient,
)
from studio.app.views_panel import CANDIDATES, SLICE, SPHERES, SPHERES_AT, TOTAL
from studio.sim.scene import load_named


def _node(app, name: str):
    return app.server.scene.get_handle_by_name(name)


def test_every_view_is_hidden_until_asked_for(app):
    for name in (SPHERES, TOTAL, SLICE, f"{CANDIDATES}/chosen"):
        assert _node(app, name) is None
    views = app.views
    assert not any(
        h.value
        for h in (views.show_spheres, views.show_total, views.show_slice, views.show_candidates)
    )


def test_spheres_follow_the_ghost_and_the_arm(app):
    views = app.views
    views.show_spheres.value = True
    until(lambda: _node(app, SPHERES) is not None)
    preview = app.preview
    app.watch.ghost_slider.value = 5
    expected = ghost_sphere_view(preview, app.picked(preview), 4).centres
    until(lambda: np.allclose(_node(app, SPHERES).batched_positions, expected, atol=1e-6))
    handle = _node(app, SPHERES)
    np.testing.assert_allclose(handle.batched_scales, preview.sphere_radii, atol=1e-7)
    views.spheres_at.value = SPHERES_AT[1]
    arm = app.arm_spheres.centres
    until(lambda: np.allclose(_node(app, SPHERES).batched_positions, arm, atol=1e-6))
    assert np.abs(arm - expected).max() > 1e-3  # the ghost's waypoint is elsewhere
    views.show_spheres.value = False
    until(lambda: _node(app, SPHERES) is None)
    views.spheres_at.value = SPHERES_AT[0]


def test_total_gradient_arrows_are_the_sum_of_the_terms_at_the_step(app):
    app.views.show_total.value = True
    until(lambda: _node(app, TOTAL) is not None)
    preview = app.preview
    app.watch.step_slider.value = 1
    start = preview.guided_paths[1].reshape(-1, 3)
    expected = arrow_points(start, total_gradient(preview)[1])
    until(lambda: np.allclose(_node(app, TOTAL).points, expected, atol=1e-6))
    assert _node(app, f"{TOTAL}/label") is not None
    app.views.show_total.value = False
    until(lambda: _node(app, TOTAL) is None)


def test_energy_plot_marker_follows_the_step_and_the_weighting(app):
    app.watch.step_slider.value = 2
    until(lambda: np.isfinite(app.watch.energy_plot.data[-1]).sum() == 2)
    marker = app.watch.energy_plot.data[-1]
    assert list(np.flatnonzero(np.isfinite(marker))) == [2, 3]
    assert "unweighted energy L" in app.watch.energy_plot.title
    app.views.plot_weighted.value = True
    until(lambda: "weighted energy λ·L" in app.watch.energy_plot.title)
    assert app.watch.energy_plot.series[-2]["label"] == "total Σ λ·L"
    app.views.plot_weighted.value = False
    until(lambda: "unweighted" in app.watch.energy_plot.title)


def _drawn_on(points: np.ndarray, x: float) -> bool:
    return len(points) > 0 and bool(np.allclose(points[:, 0], x, atol=5e-4))


def test_slice_shows_the_fields_distance_at_the_chosen_plane(app):
    views = app.views
    views.show_slice.value = True
    until(lambda: _node(app, SLICE) is not None)
    views.slice_axis.value = "x"
    until(lambda: views.slice_position.min == app.session.field.lower[0])
    # a plane through an obstacle of the scene (the target and the arm are neutral, not in it)
    scene = load_named(app.session.scene, app.session.scene_seed)
    plane = round(float(scene.object("grey_block").position[0]), 2)
    views.slice_position.value = plane
    # drawn on the plane, and not empty (an empty drawing is on every plane)
    until(lambda: _drawn_on(_node(app, SLICE).points, plane))
    assert app.worker.wait_idle(30)
    handle = _node(app, SLICE)
    field = app._field_cache[1]
    box = app.session.field
    view = field_slice(field, box.lower, box.upper, "x", plane, 2 * app.session.knobs.barrier)
    near = view.distance < view.top  # farther points are left out of the drawing
    assert 0 < near.sum() < len(near)
    np.testing.assert_allclose(handle.points, view.points[near], atol=5e-4)  # sent as float16
    np.testing.assert_array_equal(handle.colors, view.colours[near])
    with torch.no_grad():
        queried = field(torch.from_numpy(view.points.astype(np.float32))).numpy()
    np.testing.assert_allclose(view.distance, queried, atol=1e-6)
    assert view.distance.min() < 0.03  # the plane cuts the obstacle
    views.show_slice.value = False
    until(lambda: _node(app, SLICE) is None)
    views.slice_axis.value = "z"


def test_candidates_show_the_selection_and_the_chosen_one(app):
    assert app.session.knobs.init_selection
    app.views.show_candidates.value = True
    until(lambda: _node(app, f"{CANDIDATES}/chosen") is not None)
    preview = app.preview
    others, chosen = candidate_segments(preview, app.picked(preview))
    np.testing.assert_allclose(_node(app, f"{CANDIDATES}/chosen").points, chosen, atol=1e-6)
    np.testing.assert_allclose(_node(app, f"{CANDIDATES}/others").points, others, atol=1e-6)
    app.set_knob("init_selection", False)
    assert app.worker.wait_idle(60)
    assert _node(app, f"{CANDIDATES}/chosen") is None
    assert "selection is off" in app.views.candidates_text.content
    app.set_knob("init_selection", True)
    app.views.show_candidates.value = False
    assert app.worker.wait_idle(60)
    until(lambda: _node(app, f"{CANDIDATES}/chosen") is None)
