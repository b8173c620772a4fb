"""The studio's session state, worker, file readers and meshes, without a server."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from energies.config import ConfigError
from studio.app.clouds import MAX_POINTS, load_cloud_bytes, prepare_cloud
from studio.app.command import load_any_policy
from studio.app.state import Attractor, Knobs, Session, WristTrack, session_from_json
from studio.app.worker import LatestWorker
from studio.app.wrist_import import parse_wrist_file, resample, smooth
from studio.perception.cloud import Cloud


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
    started, gate = threading.Event(), threading.Event()
    worker.submit(lambda: (started.set(), gate.wait(30)), None)
    assert started.wait(30)  # the first job is running; the next 20 pile up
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


def test_the_clearance_is_never_a_negative_zero():
    from studio.app.episodes import centimetres, episode_report
    from studio.control.rollout import EpisodeResult

    assert [centimetres(m) for m in (-0.0004, -0.0, 0.0, -0.004, 0.0123)] == [
        "0.0",
        "0.0",
        "0.0",
        "-0.4",
        "1.2",
    ]
    result = EpisodeResult("s", 0, "pick", "red_cube", None, False, True)
    assert "smallest clearance: 0.0 cm" in episode_report(result, -0.00001)
