"""The studio's wrist paths (recorded, drawn, loaded, saved) on a real viser server (port 0), no
browser."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest
from studio_fixtures import until


def test_recorded_wrist_path_has_timestamps(app):
    app.paths.toggle_record()
    for k in range(8):  # drag the wrist gizmo, as a person would in the browser
        position = (0.4 + 0.02 * k, 0.0, 0.4 - 0.01 * k)
        app.paths.wrist_gizmo.position = position
        recording = app.paths.recording
        until(lambda r=recording, p=position: len(r) > 1 and np.allclose(r[-1][1], p))
    assert app.server.scene.get_handle_by_name("/paths/_live/0") is not None  # drawn as it grows
    app.paths.toggle_record()
    assert app.server.scene.get_handle_by_name("/paths/_live/0") is None
    assert app.worker.wait_idle(60)
    track = app.session.paths[app.session.active_path]
    # each of the 8 positions (the first is where the gizmo starts) was sampled at least once;
    # the repeats of a gizmo standing still between moves are dropped
    assert len(track.positions) == 8
    assert track.timestamps is not None and track.timestamps[0] == 0.0
    assert all(b > a for a, b in zip(track.timestamps, track.timestamps[1:], strict=False))
    assert np.allclose(track.positions[-1], (0.54, 0.0, 0.33))
    assert any(name.startswith("demo:") for name in app.preview.gradients)


def test_active_path_shows_none_after_an_import_without_one(app):
    without = replace(app.session, paths={}, active_path=None).guidance_config().to_json()
    name = app.paths.add_path(np.array([[0.3, 0.1, 0.4], [0.5, 0.1, 0.3]]), None, "kept")
    assert app.worker.wait_idle(60) and app.paths.path_dropdown.value == name
    assert app.config.import_config_text(json.dumps(without), "without.json")
    assert app.worker.wait_idle(60)
    assert app.session.active_path is None and name in app.session.paths  # kept, not active
    assert app.paths.path_dropdown.value == "(none)"
    assert not any(k.startswith("demo:") for k in app.preview.gradients)
    app.paths.path_dropdown.value = name  # chosen again, then unchosen in the dropdown
    assert app.worker.wait_idle(60) and app.session.active_path == name
    app.paths.path_dropdown.value = "(none)"
    assert app.worker.wait_idle(60) and app.session.active_path is None
    app.paths.delete_path(name)
    assert app.worker.wait_idle(60)


def test_recordings_are_offered_and_load_as_the_active_path(app):
    from studio.paths import recordings_dir
    from studio.wrist.path import load

    shipped = sorted(p.stem for p in recordings_dir().glob("*.json"))
    assert shipped and set(shipped) <= set(app.paths.recording_dropdown.options)
    app.paths.recording_dropdown.value = shipped[0]
    app.paths.load_recording(app.paths.recording_dropdown.value)  # what the Load button does
    assert app.worker.wait_idle(60)
    recorded = load(recordings_dir() / f"{shipped[0]}.json")
    assert app.session.active_path == shipped[0] and app.paths.path_dropdown.value == shipped[0]
    # tabletop has no anchor object, so the path stays where it was recorded
    assert np.allclose(app.session.paths[shipped[0]].positions, recorded.positions)
    assert f"demo:{shipped[0]}" in app.preview.gradients
    app.paths.delete_path(shipped[0])
    assert app.worker.wait_idle(60)


def test_drawn_points_lie_at_the_height_slider(app):
    app.paths.draw_height.value = 0.3
    app.paths.toggle_draw()
    origin = np.array([1.4, -1.0, 0.9])
    for target in ([0.5, 0.0, 0.0], [0.6, 0.2, 0.0], [0.4, 0.1, 0.1]):
        direction = np.array(target) - origin
        point = app.paths.draw_point(origin, direction / np.linalg.norm(direction))
        assert point is not None and point[2] == pytest.approx(0.3)
        off = np.cross(point - origin, direction) / np.linalg.norm(direction)
        assert np.linalg.norm(off) < 1e-9  # on the click ray: under the cursor
    assert app.paths.draw_point(origin, np.array([1.0, 0.0, 0.0])) is None  # parallel to the plane
    app.paths.toggle_draw()
    assert app.worker.wait_idle(60)
    track = app.session.paths[app.session.active_path]
    assert len(track.positions) == 3 and all(p[2] == pytest.approx(0.3) for p in track.positions)
    app.paths.delete_path(app.session.active_path)
    assert app.worker.wait_idle(60)


def test_save_errors_give_gui_advice(app, tmp_path, monkeypatch):
    from studio.paths import recordings_dir

    monkeypatch.setenv("OMNIGUIDE_HOME", str(tmp_path))  # saved paths go to the user's folder
    name = app.paths.add_path(np.array([[0.3, 0.0, 0.4], [0.5, 0.0, 0.3]]), None, "advice")
    assert app.paths.save_path("mine") == tmp_path / "recordings" / "mine.json"
    assert "mine" in app.paths.recording_dropdown.options
    assert app.paths.save_path("mine") is None
    assert "choose another name" in app.report and "overwrite" not in app.report
    shipped = sorted(p.stem for p in recordings_dir().glob("*.json"))[0]
    assert app.paths.save_path(shipped) is None  # nor in front of a shipped recording
    assert not (tmp_path / "recordings" / f"{shipped}.json").exists()
    assert (
        app.paths.save_path("../escape") is None and not (tmp_path.parent / "escape.json").exists()
    )
    app.paths.delete_path(name)
    assert app.worker.wait_idle(60)
