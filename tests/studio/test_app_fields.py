"""The studio's fields, sliders and config import/export on a real viser server (port 0), no
browser."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np

from energies.config import load
from studio.app.state import session_from_json


def test_attractor_arrows_point_at_the_attractor(app):
    target = np.array([0.55, 0.2, 0.1])
    name = app.fields.add_attractor(tuple(target))
    assert app.worker.wait_idle(60)
    preview = app.preview
    k = len(preview.taus) - 1
    pull = -preview.gradients[name][k].reshape(-1, 3)  # drawn arrows: the descent direction
    towards = target - preview.guided_paths[k].reshape(-1, 3)
    cosine = (pull * towards).sum(1) / (
        np.linalg.norm(pull, axis=1) * np.linalg.norm(towards, axis=1) + 1e-12
    )
    assert np.all(cosine > 0.999)  # ∇ of ‖x − x*‖²/(2σ²) is exactly along x − x*
    app.fields.delete_field(name)
    assert app.worker.wait_idle(60)
    assert name not in app.preview.gradients


def test_slider_changes_resample_and_persist(app):
    before = app.previews
    app.set_knob("collision_weight", 3.0)
    assert app.worker.wait_idle(60)
    assert app.previews > before
    saved = session_from_json(
        __import__("json").loads(app.session_path.read_text()), str(app.session_path)
    )
    assert saved.knobs.collision_weight == 3.0


def test_bad_config_import_leaves_the_session_as_it_was(app):
    before = app.session
    assert not app.config.import_config_text(
        '{"format": "omniguide.guidance", "version": 7}', "x.json"
    )
    assert app.session == before
    assert app.report.startswith("Config not imported: x.json") and "version" in app.report
    assert not app.config.import_config_text("{not json", "y.json")
    assert app.session == before
    assert app.report.startswith("Config not imported: y.json: not valid JSON")


def test_import_of_an_export_restores_it(app):
    exported = app.session.guidance_config().to_json()
    app.set_knob("barrier", 0.33)
    assert app.worker.wait_idle(60)
    import json

    assert app.config.import_config_text(json.dumps(exported), "exported.json")
    assert app.session.guidance_config().to_json() == exported


def test_an_uploaded_config_that_extends_one_extends_the_shipped_one(app):
    from studio.configs import CONFIG_DIR, shipped_config

    text = (CONFIG_DIR / "semantic_modes.json").read_text()
    assert '"extends"' in text  # written as what it changes in semantic.json
    assert app.config.import_config_text(text, "semantic_modes.json")
    attractor = next(t for t in app.session.guidance_config().terms if t.name == "attractor")
    assert attractor.weight == 1.0  # semantic.json's is 5
    assert attractor == next(
        t for t in shipped_config("semantic_modes.json").terms if t.name == "attractor"
    )


def test_config_saved_beside_the_scene_is_no_scene(app, tmp_path, monkeypatch):
    import studio.sim.scene as scenes

    monkeypatch.setenv("OMNIGUIDE_HOME", str(tmp_path))  # the user data directory, not the package
    before = scenes.shipped_scenes()
    target = app.config.save_beside_scene()
    assert target == tmp_path / "scenes" / "tabletop.guidance.json"
    assert load(target) == app.session.guidance_config()
    assert app.config.save_beside_scene() is None  # never over an existing file
    assert "rename or delete that file" in app.report and "overwrite" not in app.report
    assert scenes.shipped_scenes() == before


def test_sliders_and_session_reader_share_one_table_of_ranges(app):
    from studio.app.ranges import FIELD_SIZE, KNOB_RANGES, SAMPLES

    for name, rng in KNOB_RANGES.items():
        handle = app.guidance.sliders[name]
        assert (handle.min, handle.max, handle.step) == (rng.low, rng.high, rng.step), name
    assert (app.guidance.samples_slider.min, app.guidance.samples_slider.max) == (
        SAMPLES.low,
        SAMPLES.high,
    )
    assert (app.fields.field_size.min, app.fields.field_size.max) == (
        FIELD_SIZE.low,
        FIELD_SIZE.high,
    )


def test_an_import_out_of_the_sliders_range_is_refused_with_the_range(app):
    config = replace(app.session, knobs=replace(app.session.knobs, clip=500.0)).guidance_config()
    before = app.session
    assert not app.config.import_config_text(json.dumps(config.to_json()), "wide.json")
    assert app.session == before
    assert "wide.json: clip α = 500 is outside the studio's range [0.1, 100]" in app.report


def test_arrows_of_removed_terms_leave_the_scene(app):
    scene = app.server.scene
    without = app.session.guidance_config().to_json()
    name = app.fields.add_attractor((0.5, 0.1, 0.15))
    assert app.worker.wait_idle(60)
    assert scene.get_handle_by_name(f"/arrows/{name}") is not None
    app.fields.delete_field(name)
    assert app.worker.wait_idle(60)
    assert scene.get_handle_by_name(f"/arrows/{name}") is None
    assert scene.get_handle_by_name("/arrows/collision") is not None  # the others stay
    name = app.fields.add_attractor((0.5, 0.1, 0.15))
    assert app.worker.wait_idle(60)
    assert app.config.import_config_text(json.dumps(without), "without.json")
    assert app.worker.wait_idle(60)
    assert scene.get_handle_by_name(f"/arrows/{name}") is None
    path = app.paths.add_path(np.array([[0.3, 0.0, 0.4], [0.5, 0.0, 0.3]]), None, "gone")
    assert app.worker.wait_idle(60)
    assert scene.get_handle_by_name(f"/arrows/demo:{path}") is not None
    app.paths.delete_path(path)
    app.switch_scene("single_pick", 0)
    assert app.worker.wait_idle(120)
    assert scene.get_handle_by_name(f"/arrows/demo:{path}") is None
    app.switch_scene("tabletop", 0)
    assert app.worker.wait_idle(120)
    assert scene.get_handle_by_name(f"/arrows/demo:{path}") is None


def test_a_new_field_is_selected_so_the_size_slider_edits_it(app):
    first = app.fields.add_attractor((0.5, 0.2, 0.1))
    second = app.fields.add_repeller((0.45, -0.1, 0.3), 0.05)
    assert app.fields.field_dropdown.value == second and app.fields.field_size.value == 0.05
    app.fields.field_size.value = 0.09
    third = app.fields.add_attractor((0.5, -0.2, 0.1))
    assert app.fields.field_dropdown.value == third
    app.fields.field_size.value = 0.33
    assert app.worker.wait_idle(60)
    sizes = {a.name: a.sigma for a in app.session.attractors}
    sizes |= {r.name: r.radius for r in app.session.repellers}
    assert (sizes[first], sizes[second], sizes[third]) == (0.2, 0.09, 0.33)
    for name in (first, second, third):
        app.fields.delete_field(name)
    assert app.worker.wait_idle(60)


def test_energies_are_labelled_unweighted_with_their_weighted_value(app):
    name = app.fields.add_attractor((0.5, 0.1, 0.2))
    assert app.worker.wait_idle(60)
    preview = app.preview
    text = app.watch.energy_text.content
    assert text.startswith("Energies L, unweighted")
    value = preview.energies[name][-1]
    weight = app.session.knobs.attractor_weight
    assert preview.weights[name] == weight
    assert f"{name}: {value:.3g} (λ·L {weight * value:.3g})" in text
    app.fields.delete_field(name)
    assert app.worker.wait_idle(60)


def test_a_typed_weight_is_clamped_before_the_preview_runs_it(app):
    """λ collision 500 + Enter used to preview λ = 500 and store it; −3 and steps 0 raised on the
    worker. Now the preview and the session see only the clamped value, and the page is told."""
    weights: list[float] = []
    app.store.subscribe(lambda _, after: weights.append(after.knobs.collision_weight))
    slider, steps = app.guidance.sliders["collision_weight"], app.guidance.sliders["steps"]
    before = (slider.value, steps.value)
    try:
        slider.value = 500.0
        assert app.worker.wait_idle(60) and app.worker.last_error is None
        assert app.session.guidance_config().terms[0].weight == 100.0
        assert app.notices[-1] == ("λ collision", "500 is outside [0, 100]; set to 100", False)
        slider.value = -3.0
        steps.value = 0
        assert app.worker.wait_idle(60) and app.worker.last_error is None
        assert (app.session.knobs.collision_weight, app.session.knobs.steps) == (0.0, 1)
        assert len(app.preview.taus) == 1 and not app._failed  # the one step, from τ = 0
        assert all(0.0 <= w <= 100.0 for w in weights)
    finally:
        slider.value, steps.value = before
        assert app.worker.wait_idle(60)
