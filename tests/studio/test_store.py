"""The studio's session store (studio.app.store): no viser, saved on each change, listeners told."""

from __future__ import annotations

import json
import logging
import re
import subprocess
import sys
import threading
from dataclasses import replace

import pytest

from energies.validation import ConfigError
from studio.app.state import Attractor, Knobs, Session, WristTrack, load_session, save_session
from studio.app.store import SessionStore

SCENES = ("tabletop", "single_pick")


def test_the_store_and_the_drawing_functions_import_no_viser():
    code = (
        "import sys\n"
        "import studio.app.store, studio.app.drawing\n"
        "loaded = sorted(m for m in sys.modules if m == 'viser' or m.startswith('viser.'))\n"
        "print(loaded)\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, check=True
    )
    assert done.stdout.strip() == "[]", done.stdout


def test_a_change_is_saved_and_told_to_every_listener_in_order(tmp_path):
    path = tmp_path / "session.json"
    store = SessionStore(Session(), path)
    heard: list[tuple[str, Session, Session]] = []
    store.subscribe(lambda before, after: heard.append(("first", before, after)))
    store.subscribe(lambda before, after: heard.append(("second", before, after)))
    after = store.update(samples=7, scene_seed=2)
    assert store.session == after == Session(samples=7, scene_seed=2)
    assert [(who, b, a) for who, b, a in heard] == [
        ("first", Session(), after),
        ("second", Session(), after),
    ]
    assert load_session(path).to_json() == after.to_json()  # saved on the change
    store.set_knob("barrier", 0.2)
    assert store.session.knobs == Knobs(barrier=0.2)  # only that knob
    assert store.session.samples == 7
    assert load_session(path).knobs.barrier == 0.2
    imported = Session(attractors=(Attractor("a1", (0.5, 0.0, 0.1)),))
    store.put(imported)
    assert store.session == imported and heard[-1][1:] == (
        Session(samples=7, scene_seed=2, knobs=Knobs(barrier=0.2)),
        imported,
    )
    assert load_session(path).to_json() == imported.to_json()


def test_a_listener_runs_under_the_lock_and_sees_the_new_session():
    """While a listener runs (the studio's queues a preview), no other thread sees the change
    half-done: a reader waits for the lock."""
    store = SessionStore()
    inside = threading.Event()
    release = threading.Event()
    seen: list[int] = []

    def slow(before: Session, after: Session) -> None:
        seen.append(store.session.samples)  # the listener sees the new value
        inside.set()
        release.wait(5)

    store.subscribe(slow)
    writer = threading.Thread(target=lambda: store.update(samples=9))
    writer.start()
    assert inside.wait(5)
    read: list[int] = []
    reader = threading.Thread(target=lambda: read.append(store.session.samples))
    reader.start()
    reader.join(0.2)
    assert reader.is_alive() and not read  # blocked until the listeners are done
    release.set()
    writer.join(5)
    reader.join(5)
    assert seen == [9] and read == [9]


def test_a_store_without_a_file_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    store = SessionStore()
    store.update(samples=3)
    assert store.path is None and list(tmp_path.iterdir()) == []


def test_open_restores_a_saved_session_and_the_command_line_wins(tmp_path):
    path = tmp_path / "session.json"
    saved = Session(scene="single_pick", scene_seed=4, samples=5, task_relevant=("red_cube",))
    path.write_text(json.dumps(saved.to_json()))
    assert SessionStore.open(path, SCENES).session.to_json() == saved.to_json()
    assert SessionStore.open(tmp_path / "none.json", SCENES).session == Session()
    assert SessionStore.open(None, SCENES).session == Session()
    store = SessionStore.open(path, SCENES, scene="tabletop")
    assert (store.session.scene, store.session.scene_seed) == ("tabletop", 4)
    assert store.session.samples == 5  # the rest is kept
    assert SessionStore.open(path, SCENES, seed=9).session.scene_seed == 9
    with pytest.raises(ValueError, match="no scene 'nowhere'"):
        SessionStore.open(path, SCENES, scene="nowhere")


def test_fresh_makes_a_new_session_only_after_the_scene_is_set(tmp_path):
    # `fresh` sees the command line's scene and seed; a saved session is never remade by it.
    seen: list[tuple[str, int]] = []

    def fresh(session: Session) -> Session:
        seen.append((session.scene, session.scene_seed))
        return replace(session, samples=7)

    made = SessionStore.open(tmp_path / "none.json", SCENES, "single_pick", 3, fresh=fresh)
    assert seen == [("single_pick", 3)] and made.session.samples == 7
    path = tmp_path / "session.json"
    path.write_text(json.dumps(Session(samples=5).to_json()))
    assert SessionStore.open(path, SCENES, fresh=fresh).session.samples == 5
    assert len(seen) == 1
    path.write_text("{not json")  # set aside: the studio starts on a fresh session
    assert SessionStore.open(path, SCENES, fresh=fresh).session.samples == 7
    assert len(seen) == 2 and not path.exists()


def test_open_moves_a_session_off_a_scene_no_longer_shipped(tmp_path, caplog):
    path = tmp_path / "session.json"
    path.write_text(json.dumps(Session(scene="gone", task_relevant=("cube",)).to_json()))
    with caplog.at_level(logging.WARNING):
        store = SessionStore.open(path, SCENES)
    assert store.session.scene == Session.scene and store.session.task_relevant == ()
    assert any("no scene 'gone' any more" in r.getMessage() for r in caplog.records)


@pytest.mark.parametrize(
    ("session", "field"),
    [
        (Session(attractors=(Attractor("a1", (0.5, 0.0, 0.1)),) * 2), r"terms\[3\]\.name"),
        (Session(attractors=(Attractor("a1", (0.5, 0.0, float("nan"))),)), r"terms\[2\]\.target"),
        (Session(paths={"p": WristTrack(((0.1, 0.2, 0.3),))}), r"paths\.p\.positions"),
        (Session(samples=0), "samples"),
    ],
)
def test_a_session_its_reader_would_refuse_is_never_written(tmp_path, session, field):
    """save_session validates the document it is about to write with the reader's own schema:
    the error names the file and the field, and no file (nor temporary file) appears; the
    store refuses such a change before making it."""
    path = tmp_path / "session.json"
    with pytest.raises(ConfigError, match=rf"^{re.escape(str(path))}: (guidance: )?{field}"):
        save_session(session, path)
    assert list(tmp_path.iterdir()) == []
    store = SessionStore(Session(), path)
    heard: list[Session] = []
    store.subscribe(lambda before, after: heard.append(after))
    with pytest.raises(ConfigError):
        store.put(session)
    assert store.session == Session() and heard == [] and list(tmp_path.iterdir()) == []
    store.update(samples=3)  # a good change still goes through
    assert load_session(path).samples == 3


def test_importing_a_shipped_config_keeps_its_attractor_and_orientation_terms():
    """semantic.json and composition.json name their orientation term "orientation", at the
    attractor's target: the import ties it to that attractor, and the export writes both terms
    back with their targets, weights and waypoints (the orientation's name becomes the studio's
    "attractor:orientation")."""
    from energies.config import AttractorTerm, OrientationTerm, load
    from studio.eval.experiments import CONFIG_DIR

    for name in ("semantic.json", "composition.json"):
        config = load(CONFIG_DIR / name)
        session = Session().with_config(config, name)
        assert [a.orientation for a in session.attractors] == [True]
        exported = session.guidance_config()
        for kind in (AttractorTerm, OrientationTerm):
            before = [t for t in config.terms if isinstance(t, kind)]
            after = [t for t in exported.terms if isinstance(t, kind)]
            assert [(t.target, t.weight, t.waypoints) for t in after] == [
                (t.target, t.weight, t.waypoints) for t in before
            ]
        assert Session().with_config(exported, name).guidance_config() == exported


def test_an_orientation_term_without_an_attractor_is_refused_by_name():
    from energies.config import AttractorTerm, GuidanceConfig, OrientationTerm

    config = GuidanceConfig(
        (
            AttractorTerm((0.5, 0.0, 0.1), name="cube", waypoints="last"),
            OrientationTerm((0.2, 0.3, 0.1), name="approach"),
        )
    )
    with pytest.raises(ConfigError, match="in.json: terms: orientation term 'approach' has no a"):
        Session().with_config(config, "in.json")
    at = (0.5, 0.0, 0.1)
    config = GuidanceConfig(
        (
            AttractorTerm(at, name="other"),
            AttractorTerm(at, name="cube", waypoints="last"),
            OrientationTerm(at, name="cube:orientation", waypoints=3),
        )
    )
    session = Session().with_config(config, "in.json")  # two at its target: tied by its name
    other, cube = session.attractors
    assert not other.orientation
    assert (cube.orientation, cube.waypoints, cube.orientation_waypoints) == (True, "last", 3)
    kept = (AttractorTerm, OrientationTerm)
    assert [t for t in session.guidance_config().terms if isinstance(t, kept)] == list(config.terms)
