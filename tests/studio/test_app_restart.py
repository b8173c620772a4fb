"""The studio restarted from its session file, and started from saved, out-of-range or corrupt
ones, each test on its own fresh studio (a real viser server on port 0, no browser)."""

from __future__ import annotations

import json
import logging
from dataclasses import replace
from pathlib import Path

import pytest
import viser
from studio_fixtures import running_studio

from energies.config import load
from studio.app.state import Attractor, Knobs, Session, session_from_json
from studio.app.store import SessionStore
from studio.configs import CONFIG_DIR, placed_config
from studio.sim.scene import load_named


@pytest.fixture(scope="module")
def policy():
    from studio.policies.checkpoint import load_policy

    return load_policy()


@pytest.fixture
def app(policy, tmp_path):
    """A fresh studio for each test here: each restarts from what its studio saved."""
    with running_studio(policy, tmp_path / "studio" / "session.json") as studio:
        yield studio


def test_restart_restores_the_session(app):
    from studio.app.app import StudioApp

    app.fields.add_repeller((0.45, 0.1, 0.3), 0.07)
    assert app.worker.wait_idle(60)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    again = StudioApp(server, app.policy, session_path=app.session_path)
    try:
        assert again.worker.wait_idle(120)
        assert again.session.guidance_config() == app.session.guidance_config()
        assert replace(again.session, paths={}) == replace(app.session, paths={})
        assert again.session.paths == app.session.paths
    finally:
        again.close()
        server.stop()


def test_command_line_scene_overrides_the_saved_one(app):
    from studio.app.app import StudioApp

    app.fields.add_repeller((0.4, -0.2, 0.35), 0.04)  # a saved field the restart must keep
    assert app.worker.wait_idle(120)
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        with pytest.raises(ValueError, match="no scene"):
            StudioApp(server, app.policy, scene="nowhere", session_path=app.session_path)
        again = StudioApp(server, app.policy, scene="single_pick", session_path=app.session_path)
        try:
            assert again.worker.wait_idle(120)
            assert again.session.scene == "single_pick"
            assert again.world.scene.name == "single_pick"
            assert app.session.repellers  # so that keeping them says something
            assert replace(again.session, scene=app.session.scene) == app.session  # the rest kept
        finally:
            again.close()
    finally:
        server.stop()


CONFIGS = sorted(
    (Path(__file__).resolve().parents[2] / "studio" / "eval" / "configs").glob("*.json")
)


def test_every_shipped_config_fits_the_sliders_and_survives_a_restart(policy, tmp_path):
    assert len(CONFIGS) >= 4
    session_path = tmp_path / "session.json"
    with running_studio(policy, session_path) as first:
        for path in CONFIGS:
            assert first.config.import_config_text(path.read_text(), path.name), first.report
        collision = CONFIGS[[p.name for p in CONFIGS].index("collision.json")]
        assert first.config.import_config_text(collision.read_text(), collision.name)
        shipped = load(collision)
        assert first.session.guidance_config() == shipped  # support, groups, zones kept too
    with running_studio(policy, session_path) as again:  # it used to refuse to start (α = 60)
        assert again.session.guidance_config() == shipped
        assert again.guidance.sliders["clip"].value == shipped.sampler.clip
        assert again.guidance.sliders["clip"].max >= 60.0


def test_a_saved_session_out_of_range_starts_clamped_with_a_warning(policy, tmp_path, caplog):
    session = Session(
        scene="no_longer_shipped",
        attractors=(Attractor("far", (0.5, 0.0, 0.2), sigma=2.0),),
        knobs=Knobs(clip=500.0, steps=80, barrier=0.15),
        samples=40,
    )
    path = tmp_path / "session.json"
    path.write_text(json.dumps(session.to_json()))
    with caplog.at_level(logging.WARNING), running_studio(policy, path) as studio:
        assert studio.session.knobs.clip == 100.0 and studio.guidance.sliders["clip"].value == 100.0
        assert studio.session.knobs.steps == 30 and studio.guidance.sliders["steps"].value == 30
        assert studio.session.samples == 16 and studio.guidance.samples_slider.value == 16
        assert studio.session.attractors[0].sigma == 0.5
        assert studio.session.knobs.barrier == 0.15  # what was in range is kept
        assert studio.session.scene == "tabletop" and studio.world.scene.name == "tabletop"
    warned = " ".join(r.getMessage() for r in caplog.records if r.levelno == logging.WARNING)
    assert "clip α = 500 is outside [0.1, 100]; clamped" in warned
    assert "steps = 80" in warned and "samples = 40" in warned and "far σ_S" in warned
    assert "no scene 'no_longer_shipped'" in warned


def _is_fresh(session: Session, conditioned: bool) -> bool:
    """A new session on the default scene: the sliders on the config eval runs there (tabletop
    is in no experiment and its instruction names one of two cubes: family_choice's narrow
    barriers and attractor, a mode policy's weaker), placed on its scene, the rest as a
    Session() has it."""
    name = "composition_modes.json" if conditioned else "composition_narrow.json"
    shipped = placed_config(load(CONFIG_DIR / name), load_named("tabletop", Session().scene_seed))
    rest = replace(Session().with_config(shipped), policy=session.policy)
    # The session names the attractor's orientation term after it; the rest is the config's.
    made = session.guidance_config()
    same_terms = [replace(t, name="") for t in made.terms] == [
        replace(t, name="") for t in shipped.terms
    ]
    return same_terms and made.sampler == shipped.sampler and session == rest


def test_a_corrupt_session_file_is_set_aside_and_the_studio_starts_fresh(policy, tmp_path, caplog):
    path = tmp_path / "session.json"
    corrupt = b'\xff\xfe{"format": "omniguide.studio_session", trunc'
    path.write_bytes(corrupt)
    with caplog.at_level(logging.WARNING), running_studio(policy, path) as studio:
        assert _is_fresh(studio.session, policy.conditioned)
        kept = list(tmp_path.glob("session.json.bad-*"))
        assert len(kept) == 1 and kept[0].read_bytes() == corrupt  # never deleted
    assert any("set aside" in r.getMessage() for r in caplog.records)
    path.write_text('{"format": "omniguide.studio_session", "version": 1}')  # valid JSON, bad
    with running_studio(policy, path) as studio:
        assert _is_fresh(studio.session, policy.conditioned)
    assert len(list(tmp_path.glob("session.json.bad-*"))) == 2


def test_rollout_chunks_cover_the_longest_episode_and_are_saved(app, tmp_path):
    import math

    from studio.control.rollout import EPISODE_SECONDS, EXECUTE
    from studio.sim.world import CONTROL_HZ

    longest = math.ceil(max(EPISODE_SECONDS.values()) * CONTROL_HZ / EXECUTE)
    assert Session().rollout_chunks == longest == app.execution.rollout_chunks.max
    fresh = tmp_path / "fresh.json"
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    from studio.app.app import StudioApp

    again = StudioApp(server, app.policy, session_path=fresh)
    try:
        assert again.worker.wait_idle(120)
        assert again.execution.rollout_chunks.value == longest
        previews = again.previews
        again.execution.rollout_chunks.value = 5
        assert again.worker.wait_idle(60) and again.previews == previews  # nothing to resample
        assert json.loads(fresh.read_text())["rollout_chunks"] == 5
        assert SessionStore.open(fresh, ("tabletop",)).session.rollout_chunks == 5
        again.execution.rollout_chunks.value = 99
        assert again.session.rollout_chunks == longest
    finally:
        again.close()
        server.stop()
    old = Session().to_json()
    del old["rollout_chunks"]  # a file from before the field: the default
    assert session_from_json(old, "old.json").rollout_chunks == longest


def test_the_page_names_the_policy(app):
    from studio.app.command import policy_label
    from studio.policies.checkpoint import BUNDLED

    assert app.policy_text.content == "Policy: **BasePolicy**"  # no name given: its type
    assert policy_label(None) == f"{BUNDLED.name} (bundled)"
    assert policy_label(str(BUNDLED.with_name("modes_reach.pt"))) == "modes_reach.pt"
    assert policy_label("studio.policies.checkpoint:load_policy") == (
        "studio.policies.checkpoint:load_policy"
    )
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    from studio.app.app import StudioApp

    named = StudioApp(server, app.policy, policy_name="modes_reach.pt")
    try:
        assert named.worker.wait_idle(120)
        assert named.policy_text.content == "Policy: **modes_reach.pt**"
    finally:
        named.close()
        server.stop()
