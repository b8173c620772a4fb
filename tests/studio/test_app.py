"""The studio's state and handlers on a real viser server (port 0), no browser."""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import viser
from studio_fixtures import running_studio

from energies.config import ConfigError, load
from studio.app.clouds import MAX_POINTS, load_cloud_bytes, prepare_cloud
from studio.app.command import load_any_policy
from studio.app.state import Attractor, Knobs, Session, WristTrack, session_from_json
from studio.app.store import SessionStore
from studio.app.worker import LatestWorker
from studio.app.wrist_import import parse_wrist_file, resample, smooth
from studio.perception.cloud import Cloud


# ----------------------------------------------------------------------------- pure state
def _session() -> Session:
    return Session(
        scene="tabletop",
        scene_seed=3,
        attractors=(
            Attractor("a1", (0.5, 0.1, 0.1), 0.15, True),
            Attractor("a2", (0.4, -0.2, 0.2)),
        ),
        paths={
            "p": WristTrack(((0.3, 0.0, 0.4), (0.4, 0.0, 0.3)), (0.0, 0.5)),
            "q": WristTrack(((0.1, 0.1, 0.1), (0.2, 0.2, 0.2))),
        },
        active_path="p",
        knobs=Knobs(collision_weight=0.7, barrier=0.12, clip=3.0, steps=7, seed=11),
        task_relevant=("red_cube",),
        samples=6,
    )


def test_config_import_restores_every_field_path_and_slider():
    session = _session()
    config = session.guidance_config()
    fresh = Session().with_config(config)
    assert fresh.guidance_config() == config
    assert fresh.knobs == session.knobs
    assert fresh.attractors == session.attractors
    assert fresh.paths["p"] == session.paths["p"] and fresh.active_path == "p"


def test_session_file_round_trip_keeps_what_a_config_does_not():
    session = _session()
    back = session_from_json(session.to_json(), "<test>")
    assert back.guidance_config() == session.guidance_config()
    assert (back.scene, back.scene_seed, back.samples) == ("tabletop", 3, 6)
    assert back.task_relevant == ("red_cube",) and set(back.paths) == {"p", "q"}
    bad = session.to_json()
    bad["guidance"]["version"] = 999  # no build reads it
    with pytest.raises(ConfigError, match="version"):
        session_from_json(bad, "<test>")


def test_latest_worker_drops_stale_requests():
    worker = LatestWorker()
    results: list[int] = []
    gate = threading.Event()
    worker.submit(lambda: gate.wait(5), None)
    time.sleep(0.05)  # the first job is running; the next 20 pile up
    for k in range(20):
        worker.submit(lambda k=k: k, results.append, key="preview")
        if k == 5:
            worker.submit(lambda: "execute", results.append)  # keyless: never dropped
    gate.set()
    assert worker.wait_idle(5)
    assert results == [19, "execute"]  # the newest preview (queued first) and the execution
    assert worker.dropped == 19
    worker.submit(lambda: 1 / 0)
    assert worker.wait_idle(5) and "ZeroDivisionError" in (worker.last_error or "")
    worker.submit(lambda: 5, results.append)
    assert worker.wait_idle(5) and results[-1] == 5  # a failure does not stop the worker
    worker.stop()


def test_bad_clouds_are_refused_with_the_file_name(tmp_path):
    with pytest.raises(ValueError, match="cloud.ply"):
        load_cloud_bytes("cloud.ply", b"not a ply file")
    header = b"ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\nproperty float y\n"
    with pytest.raises(ValueError, match="empty.ply"):
        load_cloud_bytes("empty.ply", header + b"property float z\nend_header\n")
    body = b"ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\n"
    body += b"property float z\nend_header\n0 0 0\nnan 1 1\n"
    with pytest.raises(ValueError, match="nan.ply"):
        load_cloud_bytes("nan.ply", body)
    with pytest.raises(ValueError, match=r"row.ply: line 9 \(vertex row 2: '0.5 abc 0.1'\)"):
        load_cloud_bytes("row.ply", body.replace(b"nan 1 1", b"0.5 abc 0.1"))
    with pytest.raises(ValueError, match="expected a .ply or .pcd"):
        load_cloud_bytes("cloud.txt", b"")
    huge = Cloud(np.zeros((MAX_POINTS + 1, 3), np.float32), np.zeros((MAX_POINTS + 1, 3), np.uint8))
    with pytest.raises(ValueError, match="points; at most"):
        prepare_cloud(huge, "huge.ply")


def test_large_cloud_is_down_sampled_for_display_and_field():
    rng = np.random.default_rng(0)
    points = rng.uniform(0, 1, (300_000, 3)).astype(np.float32)
    loaded = prepare_cloud(Cloud(points, np.zeros((len(points), 3), np.uint8)), "big.ply")
    assert loaded.original_count == 300_000
    assert len(loaded.display_points) == 200_000
    assert len(loaded.points) <= 101**3 and len(loaded.points) < 300_000  # on the 1 cm grid


def test_wrist_files_json_csv_npy_and_their_errors(tmp_path):
    csv = b"x,y,z,t\n0,0,0,0\n0.1,0,0,0.5\n0.2,0,0,1.0\n"
    path = parse_wrist_file("hand.csv", csv)
    assert path.positions.shape == (3, 3) and np.allclose(path.timestamps, [0, 0.5, 1.0])
    with pytest.raises(ValueError, match="x, y, z"):
        parse_wrist_file("hand.csv", b"1,2\n3,4\n")  # wrong columns
    with pytest.raises(ValueError, match="at least 2 points"):
        parse_wrist_file("hand.json", b"[[0.1, 0.2, 0.3]]")  # one point
    import io

    buffer = io.BytesIO()
    np.save(buffer, np.array([[0, 0, 0], [0.1, 0.1, 0.1]]))
    assert parse_wrist_file("hand.npy", buffer.getvalue()).timestamps is None
    with pytest.raises(ValueError, match="json, .csv or .npy"):
        parse_wrist_file("hand.txt", b"")


def test_smoothing_keeps_a_straight_line_and_resampling_spaces_points():
    line = np.linspace([0.0, 0.0, 0.0], [0.3, 0.0, 0.0], 31)
    assert np.allclose(smooth(line), line)
    noisy = line + np.random.default_rng(1).normal(0, 0.005, line.shape)
    assert np.abs(smooth(noisy) - line)[2:-2].std() < np.abs(noisy - line)[2:-2].std()
    uneven = np.array([[0.0, 0, 0], [0.02, 0, 0], [0.1, 0, 0], [0.3, 0, 0]])
    even = resample(uneven, 0.01)
    gaps = np.linalg.norm(np.diff(even, axis=0), axis=1)
    assert np.allclose(gaps, 0.01) and np.allclose(even[[0, -1]], uneven[[0, -1]])


def test_policy_from_a_factory_and_bad_specs():
    policy = load_any_policy("studio.policies.checkpoint:load_policy")
    assert hasattr(policy, "velocity") and policy.spec.horizon == 16
    with pytest.raises(ValueError, match="cannot import"):
        load_any_policy("no_such_module:make")
    with pytest.raises(ValueError, match="has no"):
        load_any_policy("studio.policies.checkpoint:nothing_here")


# ----------------------------------------------------------------------------- the app
@pytest.fixture(scope="module")
def app(tmp_path_factory):
    from studio.policies.checkpoint import load_policy

    folder = tmp_path_factory.mktemp("studio")
    with running_studio(load_policy(), folder / "session.json") as studio:
        yield studio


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


def test_recorded_wrist_path_has_timestamps(app):
    app.paths.toggle_record()
    for k in range(8):  # drag the wrist gizmo, as a person would in the browser
        app.paths.wrist_gizmo.position = (0.4 + 0.02 * k, 0.0, 0.4 - 0.01 * k)
        time.sleep(0.12)
    assert app.server.scene.get_handle_by_name("/paths/_live/0") is not None  # drawn as it grows
    app.paths.toggle_record()
    assert app.server.scene.get_handle_by_name("/paths/_live/0") is None
    assert app.worker.wait_idle(60)
    track = app.session.paths[app.session.active_path]
    assert 6 <= len(track.positions) <= 9  # standing still between moves is dropped
    assert track.timestamps is not None and track.timestamps[0] == 0.0
    assert all(b > a for a, b in zip(track.timestamps, track.timestamps[1:], strict=False))
    assert np.allclose(track.positions[-1], (0.54, 0.0, 0.33))
    assert any(name.startswith("demo:") for name in app.preview.gradients)


def test_execute_moves_the_arm_and_reports(app):
    q = app.world.joint_state()[0].copy()
    app.execute(8)
    assert app.execution.execute_button.disabled  # a rollout disables what would disturb it
    assert app.worker.wait_idle(120)
    assert not app.execution.execute_button.disabled
    assert np.abs(app.world.joint_state()[0] - q).max() > 0.01
    assert app.report.startswith("success:")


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


def test_config_saved_beside_the_scene_is_no_scene(app, tmp_path, monkeypatch):
    import studio.scene as scenes
    from energies.config import load

    monkeypatch.setenv("OMNIGUIDE_HOME", str(tmp_path))  # the user data directory, not the package
    before = scenes.shipped_scenes()
    target = app.config.save_beside_scene()
    assert target == tmp_path / "scenes" / "tabletop.guidance.json"
    assert load(target) == app.session.guidance_config()
    assert app.config.save_beside_scene() is None  # never over an existing file
    assert "rename or delete that file" in app.report and "overwrite" not in app.report
    assert scenes.shipped_scenes() == before


def test_voxel_mesh_covers_every_point():
    from studio.app.cloud_world import voxel_mesh

    points = np.random.default_rng(2).uniform(-0.2, 0.2, (500, 3))
    vertices, faces = voxel_mesh(points, 0.05)
    boxes = vertices.reshape(-1, 8, 3)
    lo, hi = boxes.min(1), boxes.max(1)
    inside = ((points[:, None] >= lo[None]) & (points[:, None] <= hi[None])).all(-1)
    assert inside.any(1).all()
    assert len(boxes) == len(np.unique(np.floor(points / 0.05), axis=0))
    assert faces.max() == len(vertices) - 1
    with pytest.raises(ValueError, match="empty"):
        voxel_mesh(np.zeros((0, 3)))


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


def test_a_picked_sample_is_the_one_executed(app):
    assert app.worker.wait_idle(60)
    app.execution.sample_dropdown.value = "2"
    preview = app.preview
    assert app.picked(preview) == 1
    start = app.world.joint_state()[0].copy()
    app.execute(1)
    assert app.worker.wait_idle(60)
    # one action of sample 2 was commanded: the arm moved towards it, not to sample 1's
    first = preview.chunks[1][0, :7]
    assert np.abs(app.world.joint_state()[0] - first).max() < np.abs(start - first).max()
    app.execution.sample_dropdown.value = "lowest energy"
    assert app.picked(app.preview) == app.preview.chosen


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


def test_command_line_scene_overrides_the_saved_one(app):
    from studio.app.app import StudioApp

    if not app.session.repellers:  # a saved field the restart must keep, whatever ran before
        app.fields.add_repeller((0.4, -0.2, 0.35), 0.04)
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


# ----------------------------------------------------------------------------- shipped configs
CONFIGS = sorted(
    (Path(__file__).resolve().parents[2] / "studio" / "eval" / "configs").glob("*.json")
)


class _BreakingPolicy:
    """The bundled policy until `broken` is set; then it raises, as a remote VLA can."""

    def __init__(self, inner) -> None:
        self.inner, self.broken = inner, False

    def __getattr__(self, name):
        return getattr(self.inner, name)

    def velocity(self, *args, **kwargs):
        if self.broken:
            raise RuntimeError("the policy server went away")
        return self.inner.velocity(*args, **kwargs)


def test_every_shipped_config_fits_the_sliders_and_survives_a_restart(app, tmp_path):
    assert len(CONFIGS) >= 4
    session_path = tmp_path / "session.json"
    with running_studio(app.policy, session_path) as first:
        for path in CONFIGS:
            assert first.config.import_config_text(path.read_text(), path.name), first.report
        collision = CONFIGS[[p.name for p in CONFIGS].index("collision.json")]
        assert first.config.import_config_text(collision.read_text(), collision.name)
        shipped = load(collision)
        assert first.session.guidance_config() == shipped  # support, groups, zones kept too
    with running_studio(app.policy, session_path) as again:  # it used to refuse to start (α = 60)
        assert again.session.guidance_config() == shipped
        assert again.guidance.sliders["clip"].value == shipped.sampler.clip
        assert again.guidance.sliders["clip"].max >= 60.0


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


def test_a_saved_session_out_of_range_starts_clamped_with_a_warning(app, tmp_path, caplog):
    session = Session(
        scene="no_longer_shipped",
        attractors=(Attractor("far", (0.5, 0.0, 0.2), sigma=2.0),),
        knobs=Knobs(clip=500.0, steps=80, barrier=0.15),
        samples=40,
    )
    path = tmp_path / "session.json"
    path.write_text(json.dumps(session.to_json()))
    with caplog.at_level(logging.WARNING), running_studio(app.policy, path) as studio:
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


def test_a_corrupt_session_file_is_set_aside_and_the_studio_starts_fresh(app, tmp_path, caplog):
    path = tmp_path / "session.json"
    corrupt = b'\xff\xfe{"format": "omniguide.studio_session", trunc'
    path.write_bytes(corrupt)
    with caplog.at_level(logging.WARNING), running_studio(app.policy, path) as studio:
        assert studio.session == Session()
        kept = list(tmp_path.glob("session.json.bad-*"))
        assert len(kept) == 1 and kept[0].read_bytes() == corrupt  # never deleted
    assert any("set aside" in r.getMessage() for r in caplog.records)
    path.write_text('{"format": "omniguide.studio_session", "version": 1}')  # valid JSON, bad
    with running_studio(app.policy, path) as studio:
        assert studio.session == Session()
    assert len(list(tmp_path.glob("session.json.bad-*"))) == 2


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


def test_a_worker_error_becomes_a_notification_and_the_status_line(app):
    broken = _BreakingPolicy(app.policy)
    app.policy = broken
    try:
        app.request_preview()
        assert app.worker.wait_idle(60)
        broken.broken = True
        app.set_knob("barrier", 0.13)  # a preview that fails
        assert app.worker.wait_idle(60)
        assert app.notices[-1] == (
            "Studio error",
            "RuntimeError: the policy server went away",
            True,
        )
        assert "RuntimeError: the policy server went away" in app.execution.status.content
        app.rollout(2)  # its first re-plan fails
        assert app.worker.wait_idle(120)
        assert (
            "Rollout" not in app.execution.status.content
            and "the policy server" in app.execution.status.content
        )
        assert (
            not app.execution.execute_button.disabled and not app.execution.rollout_button.disabled
        )
        assert not app.scene_panel.scene_dropdown.disabled
        broken.broken = False
        app.set_knob("barrier", 0.14)  # working again: the error's status line goes
        assert app.worker.wait_idle(60) and app.execution.status.content == "Ready."
    finally:
        app.policy = broken.inner
    assert app.worker.wait_idle(60)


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
    from studio.wrist_path import load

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


def test_the_field_leaves_the_table_and_the_neutral_points_out_as_eval_does(app):
    """The table top is the support term's plane, not part of the field; cloud points within the
    target border of an attractor and around the hand do not repel; clicks keep every point."""
    from studio.eval.perceive import field_floor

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


def test_play_walks_the_steps_and_pauses_where_pressed_again(app):
    assert app.worker.wait_idle(60)
    last = len(app.preview.taus) - 1
    assert last >= 3
    app.watch.step_slider.value = 0
    app.watch.play_delay = 0.3
    app.watch.toggle_play()
    deadline = time.perf_counter() + 10
    while app.watch.step_slider.value < 1 and time.perf_counter() < deadline:
        time.sleep(0.02)
    assert app.watch.play_button.label == "Pause"
    app.watch.toggle_play()  # pause
    time.sleep(0.8)
    paused_at = app.watch.step_slider.value
    assert 1 <= paused_at < last
    time.sleep(0.8)
    assert app.watch.step_slider.value == paused_at and app.watch.play_button.label == "Play"
    app.watch.play_delay = 0.0
    app.watch.toggle_play()  # resumes from there to the end
    deadline = time.perf_counter() + 10
    while app.watch.play_button.label != "Play" or app.watch.step_slider.value != last:
        assert time.perf_counter() < deadline, "Play did not reach the last step"
        time.sleep(0.02)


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


def test_repulsive_neutral_and_attractive_points_and_the_zones_on_demand(app):
    """The reference viewer's colours: the three sets partition the cloud above the table, the
    repulsive one is what the field is built from, the hand's set lies in its clearance sphere."""
    from studio.app.field_points import ATTRACTIVE, NEUTRAL, REPULSIVE
    from studio.eval.perceive import field_floor

    scene = app.server.scene
    cube = app.world.object_position(app.world.scene.task.target)
    name = app.fields.add_attractor(tuple(cube))
    assert app.worker.wait_idle(60)
    assert scene.get_handle_by_name("/field/repulsive") is None  # off by default
    app.scene_panel.show_field_points.value = True
    deadline = time.perf_counter() + 10
    while scene.get_handle_by_name("/field/repulsive") is None:
        assert time.perf_counter() < deadline
        time.sleep(0.05)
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
    deadline = time.perf_counter() + 10
    while scene.get_handle_by_name("/field/repulsive") is not None:
        assert time.perf_counter() < deadline
        time.sleep(0.05)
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


def test_rollout_chunks_cover_the_longest_episode_and_are_saved(app, tmp_path):
    import math

    from studio.rollout import EPISODE_SECONDS, EXECUTE
    from studio.world import CONTROL_HZ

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


def test_an_import_says_what_it_loaded_and_a_reset_clears_the_report(app):
    from studio.eval.experiments import CONFIG_DIR

    config = load(CONFIG_DIR / "composition.json")
    before = app.session.guidance_config()
    try:
        assert app.config.import_config_text(json.dumps(config.to_json()), "composition.json")
        assert app.notices[-1] == (
            "Config imported",
            "composition.json: 4 terms: collision λ 10, support λ 1, attractor λ 5, "
            "orientation λ 0.1",
            False,
        )
        assert app.worker.wait_idle(60)
        app.execute(2)
        assert app.worker.wait_idle(120) and app.report.startswith("success:")
        assert app.execution.status.content.startswith("success:")
        app.reset()
        assert app.report == "" and app.execution.status.content == "Ready."
        assert app.worker.wait_idle(120) and app.execution.status.content == "Ready."
    finally:
        assert app.config.import_config_text(json.dumps(before.to_json()), "before.json")
        assert app.worker.wait_idle(60)


def test_the_clearance_is_never_a_negative_zero():
    from studio.app.episodes import centimetres, episode_report
    from studio.rollout import EpisodeResult

    assert [centimetres(m) for m in (-0.0004, -0.0, 0.0, -0.004, 0.0123)] == [
        "0.0",
        "0.0",
        "0.0",
        "-0.4",
        "1.2",
    ]
    result = EpisodeResult("s", 0, "pick", "red_cube", None, False, True)
    assert "smallest clearance: 0.0 cm" in episode_report(result, -0.00001)
