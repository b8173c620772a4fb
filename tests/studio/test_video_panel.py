"""The Wrist path from video folder on its own: a viser server (port 0), a session store and the
Wrist path panel it adds paths through; uploads given as a file's name and bytes."""

from __future__ import annotations

import json
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import viser

from studio.app.paths_panel import PathsPanel
from studio.app.store import SessionStore
from studio.app.video_panel import NO_CAMERA, VideoPanel
from studio.bench import marker_video as mv


@pytest.fixture()
def server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def test_an_uploaded_marker_video_joins_the_path_list_with_its_lost_frames_reported(
    server: viser.ViserServer, tmp_path: Path
) -> None:
    store = SessionStore()
    notices: list[tuple[str, str, bool]] = []

    def notify(title: str, body: str, error: bool = False) -> None:
        notices.append((title, body, error))

    paths = PathsPanel(
        server.gui,
        server.scene,
        store,
        notify,
        lambda job: None,
        lambda: None,
        lambda: paths.refresh(store.session),
    )
    panel = VideoPanel(server.gui, paths, notify)
    cam = mv.camera(np.array([0.45, -0.55, 0.75]), np.array([0.45, 0.0, 0.3]))
    s = np.linspace(0.0, 1.0, 30)
    points = np.stack([0.3 + 0.3 * s, np.zeros(30), 0.45 - 0.2 * s], axis=1)
    poses: list[tuple[np.ndarray, np.ndarray] | None] = list(
        zip(mv.facing(cam, points), points, strict=True)
    )
    poses[20:23] = [None, None, None]
    video = mv.write_video(tmp_path / "reach.mp4", cam, 30.0, poses, 0.06)

    assert panel.load_video("reach.mp4", video.read_bytes()) is None  # no camera yet
    assert notices[-1] == ("Video not read", "upload the camera's .json file first", True)
    panel.load_camera("phone.json", b'{"width": 1280}')
    assert (
        notices[-1][0] == "Camera not loaded"
        and "phone.json: height: is required" in (notices[-1][1])
    )
    assert panel.camera is None and panel.camera_text.content == NO_CAMERA
    panel.load_camera("phone.json", json.dumps(mv.camera_json(cam)).encode())
    assert panel.camera_text.content == "Camera: phone.json, 1280x720"

    panel.load_video("broken.mp4", b"not a video")
    assert notices[-1] == (
        "Video not read",
        "broken.mp4: not a video OpenCV can read (corrupt, or an unknown codec)",
        True,
    )
    assert store.session.paths == {}

    track = panel.load_video("reach.mp4", video.read_bytes())
    assert track is not None and track.lost == (20, 21, 22)
    said = "27 of 30 frames kept; marker lost in 3 (20-22)"
    assert panel.report.content == f"reach: {said}"
    assert notices[-1] == ("Path from video", f"reach: {said}", False)
    assert store.session.active_path == "reach"
    recovered = np.array(store.session.paths["reach"].positions)
    kept = [i for i in range(30) if i not in (20, 21, 22)]
    error = recovered - points[kept]
    assert float(np.sqrt((error**2).sum(axis=1).mean())) <= 0.005
    assert paths.path_dropdown.value == "reach"
    assert server.scene.get_handle_by_name("/paths/reach") is not None
