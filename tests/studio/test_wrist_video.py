"""`omniguide wrist-path`: wrist paths recovered from marker videos rendered here with cv2 (a marker
moved along a known path, seen by a known camera, written with cv2.VideoWriter "mp4v")."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from studio.bench import marker_video as mv
from studio.cli import build_parser
from studio.cli import main as omniguide
from studio.sim.scene import load_named
from studio.wrist.path import load as load_wrist_path
from studio.wrist.video import Marker, recover, reject_jumps
from studio.wrist.video_camera import VideoCamera

FPS = 30.0
SIZE = 0.06  # m, the marker's black square
EYE, LOOK_AT = np.array([0.45, -0.55, 0.75]), np.array([0.45, 0.0, 0.3])


def truth_path(count: int = 60) -> np.ndarray:
    """(count, 3) a reach forward and down with a sideways sway, ~0.6-0.8 m from the camera."""
    s = np.linspace(0.0, 1.0, count)
    return np.stack([0.3 + 0.3 * s, 0.05 * np.sin(4 * s), 0.45 - 0.2 * s], axis=1)


@pytest.fixture(scope="module")
def cam() -> VideoCamera:
    return mv.camera(EYE, LOOK_AT)


def write_camera(folder: Path, cam: VideoCamera, **changes: object) -> Path:
    document = {**mv.camera_json(cam), **changes}
    path = folder / "camera.json"
    path.write_text(json.dumps(document))
    return path


@pytest.fixture(scope="module")
def filmed(tmp_path_factory: pytest.TempPathFactory, cam: VideoCamera) -> tuple[Path, np.ndarray]:
    """(the video, the true marker rotations) of the marker following truth_path()."""
    points = truth_path()
    turns = mv.facing(cam, points)
    video = tmp_path_factory.mktemp("video") / "reach.mp4"
    mv.write_video(video, cam, FPS, list(zip(turns, points, strict=True)), SIZE)
    return video, turns


def test_the_recovered_path_is_within_5_mm_rms_of_the_path_the_marker_followed(
    tmp_path: Path, cam: VideoCamera, filmed: tuple[Path, np.ndarray], capsys
) -> None:
    video, turns = filmed
    out = tmp_path / "reach.json"
    argv = ["wrist-path", str(video), "--camera", str(write_camera(tmp_path, cam))]
    argv += ["--marker-size", str(SIZE), "--out", str(out)]
    assert omniguide(argv) == 0
    assert "60 of 60 frames kept" in capsys.readouterr().out
    path = load_wrist_path(out)
    error = path.positions - truth_path()
    rms = float(np.sqrt((error**2).sum(axis=1).mean()))
    assert rms <= 0.005, f"RMS {1000 * rms:.2f} mm"
    assert path.timestamps is not None and path.orientations is not None
    np.testing.assert_allclose(path.timestamps, np.arange(60) / FPS, atol=1e-9)
    recovered = Rotation.from_quat(path.orientations[:, [1, 2, 3, 0]])  # wxyz in the file
    angle = np.degrees((recovered.inv() * Rotation.from_matrix(turns)).magnitude())
    # a small square's tilt is the pose's weak part (IPPE's two near-equal solutions)
    assert np.sqrt(np.mean(angle**2)) < 4.0 and angle.max() < 10.0
    assert path.anchor is None and path.scene is None


def test_an_offset_in_the_marker_frame_and_a_scene_anchor_are_applied(
    tmp_path: Path, cam: VideoCamera, filmed: tuple[Path, np.ndarray]
) -> None:
    video, turns = filmed
    offset = np.array([0.0, -0.04, -0.02])  # 4 cm down the printed marker, 2 cm behind it
    out = tmp_path / "wrist.json"
    argv = ["wrist-path", str(video), "--camera", str(write_camera(tmp_path, cam))]
    argv += ["--marker-size", str(SIZE), "--out", str(out), "--offset", *map(str, offset)]
    assert omniguide([*argv, "--scene", "drawer"]) == 0
    path = load_wrist_path(out)
    truth = truth_path() + turns @ offset
    error = path.positions - truth
    assert float(np.sqrt((error**2).sum(axis=1).mean())) <= 0.005
    cabinet = load_named("drawer").object("cabinet").position
    assert (path.scene, path.anchor, path.anchor_position) == ("drawer", "cabinet", cabinet)


def test_frames_without_the_marker_are_dropped_and_counted_and_a_jump_is_rejected(
    tmp_path: Path, cam: VideoCamera
) -> None:
    points = truth_path(40)
    turns = mv.facing(cam, points)
    poses: list[tuple[np.ndarray, np.ndarray] | None] = list(zip(turns, points, strict=True))
    for frame in range(10, 15):
        poses[frame] = None  # the hand turned away
    jumped = points[25] + np.array([0.0, 0.0, 0.2])  # 20 cm up and back in 1/30 s: 6 m/s
    poses[25] = (mv.facing(cam, jumped[None], wobble_deg=0.0)[0], jumped)
    video = mv.write_video(tmp_path / "gaps.mp4", cam, FPS, poses, SIZE)
    track = recover(video, cam, Marker(SIZE))
    assert track.frames == 40
    assert track.lost == (10, 11, 12, 13, 14)
    assert track.rejected == (25,)
    kept = [f for f in range(40) if f not in (10, 11, 12, 13, 14, 25)]
    assert track.kept == tuple(kept)
    assert track.path.timestamps is not None
    np.testing.assert_allclose(track.path.timestamps, np.array(kept) / FPS, atol=1e-9)
    error = track.path.positions - points[kept]
    assert float(np.sqrt((error**2).sum(axis=1).mean())) <= 0.005
    assert track.summary() == (
        "34 of 40 frames kept; marker lost in 5 (10-14); 1 rejected as jumps (25)"
    )


def test_a_jump_is_rejected_even_in_the_first_frame() -> None:
    times = np.arange(20) / FPS
    points = np.stack([0.5 * times, np.zeros(20), np.zeros(20)], axis=1)  # 0.5 m/s
    points[0] += [0.0, 0.3, 0.0]
    points[9] += [0.0, 0.0, -0.15]
    keep = reject_jumps(times, points, 3.0)
    assert np.flatnonzero(~keep).tolist() == [0, 9]
    assert reject_jumps(times, points, 100.0).all()


def test_a_video_without_the_marker_is_an_error_naming_it_and_nothing_is_written(
    tmp_path: Path, cam: VideoCamera, capsys
) -> None:
    video = mv.write_video(tmp_path / "empty.mp4", cam, FPS, [None] * 10, SIZE)
    out = tmp_path / "path.json"
    argv = ["wrist-path", str(video), "--camera", str(write_camera(tmp_path, cam))]
    assert omniguide([*argv, "--marker-size", str(SIZE), "--out", str(out)]) == 1
    error = capsys.readouterr().err
    assert f"{video}: marker id 0 (DICT_4X4_50) is in none of its 10 frames" in error
    assert not out.exists()


def test_a_marker_of_another_id_is_named_in_the_error(
    tmp_path: Path, cam: VideoCamera, filmed: tuple[Path, np.ndarray], capsys
) -> None:
    video, _ = filmed
    out = tmp_path / "path.json"
    argv = ["wrist-path", str(video), "--camera", str(write_camera(tmp_path, cam))]
    argv += ["--marker-size", str(SIZE), "--out", str(out), "--marker-id", "7"]
    assert omniguide(argv) == 1
    assert "marker id 7 (DICT_4X4_50) is in none of its 60 frames; it shows id [0]" in (
        capsys.readouterr().err
    )
    assert not out.exists()


@pytest.mark.parametrize("damage", ["noise", "cut"])
def test_a_corrupt_video_is_an_error_naming_it_and_nothing_is_written(
    tmp_path: Path, cam: VideoCamera, filmed: tuple[Path, np.ndarray], damage: str, capsys
) -> None:
    video = tmp_path / "broken.mp4"
    whole = filmed[0].read_bytes()
    if damage == "noise":
        video.write_bytes(np.random.default_rng(0).bytes(len(whole)))
    else:  # the first half of a real file: its index (at the end) is gone
        video.write_bytes(whole[: len(whole) // 2])
    out = tmp_path / "path.json"
    argv = ["wrist-path", str(video), "--camera", str(write_camera(tmp_path, cam))]
    assert omniguide([*argv, "--marker-size", str(SIZE), "--out", str(out)]) == 1
    error = capsys.readouterr().err
    assert f"{video}: not a video OpenCV can read" in error
    assert not out.exists()


@pytest.mark.parametrize(
    ("changes", "said"),
    [
        ({"width": "1280"}, "width: must be an integer number of pixels >= 1, got '1280'"),
        ({"intrinsics": {"fx": 900.0, "fy": 900.0, "cx": 640.0}}, "intrinsics.cy: is required"),
        ({"intrinsics": {"fx": -1.0, "fy": 9.0, "cx": 1.0, "cy": 1.0}}, "intrinsics.fx: must be"),
        ({"distortion": [0.0, 0.0, 0.0]}, "distortion: must be [k1, k2, p1, p2, k3], five finite"),
        ({"world_from_camera": np.eye(3).tolist()}, "world_from_camera: must be a 4x4 matrix"),
        ({"world_from_camera": (2 * np.eye(4)).tolist()}, "world_from_camera[3]: must be"),
        ({"world_from_camera": np.diag([1.0, 1.0, -1.0, 1.0]).tolist()}, "must hold a rotation"),
        ({"focal": 900}, "focal: is not a known field"),
        ({"width": 640}, "describes a 640x720 camera"),
    ],
)
def test_a_camera_file_with_a_wrong_field_is_an_error_naming_the_file_and_field(
    tmp_path: Path,
    cam: VideoCamera,
    filmed: tuple[Path, np.ndarray],
    changes: dict,
    said: str,
    capsys,
) -> None:
    camera = write_camera(tmp_path, cam, **changes)
    out = tmp_path / "path.json"
    argv = ["wrist-path", str(filmed[0]), "--camera", str(camera), "--marker-size", str(SIZE)]
    assert omniguide([*argv, "--out", str(out)]) == 1
    error = capsys.readouterr().err
    assert str(camera) in error and said in error
    assert not out.exists()


def test_a_camera_file_without_its_pose_says_what_is_missing(
    tmp_path: Path, cam: VideoCamera, filmed: tuple[Path, np.ndarray], capsys
) -> None:
    document = {k: v for k, v in mv.camera_json(cam).items() if k != "world_from_camera"}
    camera = tmp_path / "intrinsics.json"
    camera.write_text(json.dumps(document))
    argv = ["wrist-path", str(filmed[0]), "--camera", str(camera), "--marker-size", str(SIZE)]
    assert omniguide([*argv, "--out", str(tmp_path / "p.json")]) == 1
    assert f"{camera}: world_from_camera: is required" in capsys.readouterr().err


def test_an_existing_out_file_is_kept(
    tmp_path: Path, cam: VideoCamera, filmed: tuple[Path, np.ndarray], capsys
) -> None:
    out = tmp_path / "mine.json"
    out.write_text("a user's file")
    argv = ["wrist-path", str(filmed[0]), "--camera", str(write_camera(tmp_path, cam))]
    assert omniguide([*argv, "--marker-size", str(SIZE), "--out", str(out)]) == 1
    assert f"{out}: exists; pass --overwrite" in capsys.readouterr().err
    assert out.read_text() == "a user's file"
    assert omniguide([*argv, "--marker-size", str(SIZE), "--out", str(out), "--overwrite"]) == 0
    assert len(load_wrist_path(out).positions) == 60


def test_calibrate_recovers_the_intrinsics_of_the_camera_that_filmed_a_checkerboard(
    tmp_path: Path, capsys
) -> None:
    K = np.array([[800.0, 0.0, 470.0], [0.0, 805.0, 275.0], [0.0, 0.0, 1.0]])
    cam = VideoCamera(960, 540, K, np.zeros(5), np.eye(4))  # world = camera: the board in front
    rng = np.random.default_rng(0)
    frames = []
    for _ in range(20):
        tilt = Rotation.from_euler("xyz", rng.uniform([-35, -35, -20], [35, 35, 20]), degrees=True)
        facing_camera = np.diag([1.0, -1.0, -1.0]) @ tilt.as_matrix()
        centre = rng.uniform([-0.08, -0.05, 0.45], [0.08, 0.05, 0.7])
        frames.append(mv.checkerboard_frame(cam, facing_camera, centre, (9, 6), 0.025))
    video = mv.write_frames(tmp_path / "board.mp4", 10.0, frames)
    out = tmp_path / "phone.json"
    assert omniguide(["wrist-path", "--calibrate", str(video), "--out", str(out)]) == 0
    assert "from 20 views of 20 frames" in capsys.readouterr().out
    written = json.loads(out.read_text())
    assert set(written) == {"width", "height", "intrinsics", "distortion"}
    assert (written["width"], written["height"]) == (960, 540)
    got = written["intrinsics"]
    np.testing.assert_allclose([got["fx"], got["fy"]], [800.0, 805.0], rtol=0.01)
    np.testing.assert_allclose([got["cx"], got["cy"]], [470.0, 275.0], atol=5.0)
    assert max(abs(d) for d in written["distortion"][:4]) < 0.05


def test_calibrate_without_a_board_in_view_is_an_error_and_nothing_is_written(
    tmp_path: Path, cam: VideoCamera, capsys
) -> None:
    video = mv.write_video(tmp_path / "marker.mp4", cam, FPS, [None] * 8, SIZE)
    out = tmp_path / "phone.json"
    assert omniguide(["wrist-path", "--calibrate", str(video), "--out", str(out)]) == 1
    error = capsys.readouterr().err
    assert f"{video}: a 9x6 checkerboard (inner corners) is whole in 0 of the frames" in error
    assert not out.exists()


def test_the_cli_lists_wrist_path_and_builds_its_parser_without_opencv() -> None:
    """`omniguide --help` names wrist-path; building the parser leaves cv2 unimported (quick)."""
    probe = "import sys, studio.cli; studio.cli.build_parser(); print('cv2' in sys.modules)"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "False"
    help_text = " ".join(build_parser().format_help().split())
    assert "wrist-path a wrist path from a video of an ArUco marker" in help_text


@pytest.mark.slow  # the bench command over the shipped videos
def test_bench_wrist_video_recovers_the_drawer_recordings_into_the_user_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    """The bench films the shipped drawer recordings, recovers them with wrist-path into
    DATA_DIR/recordings (where eval looks first), anchored to the cabinet like the originals."""
    from studio import paths
    from studio.eval.experiments import recording_path

    monkeypatch.setenv(paths.HOME_ENV, str(tmp_path))
    report = tmp_path / "bench.json"
    assert omniguide(["bench", "wrist-video", "--json", str(report)]) == 0
    figures = json.loads(report.read_text())
    for drawer in ("top", "bottom"):
        written = tmp_path / "recordings" / f"drawer_{drawer}.json"
        assert recording_path("drawer", drawer) == written
        recovered, shipped = (
            load_wrist_path(written),
            load_wrist_path(paths.recordings_dir() / f"drawer_{drawer}.json"),
        )
        assert (recovered.anchor, recovered.anchor_position) == (
            shipped.anchor,
            shipped.anchor_position,
        )
        row = next(d for d in figures["drawers"] if d["drawer"] == drawer)
        assert row["kept"] == row["frames"] == len(recovered.positions)
        assert row["rms_m"] <= 0.005
        np.testing.assert_allclose(recovered.positions[-1], shipped.positions[-1], atol=0.015)
    capsys.readouterr()
    assert omniguide(["bench", "wrist-video"]) == 1  # the recordings are there: not replaced
    assert "drawer_top.json: exists" in capsys.readouterr().err
