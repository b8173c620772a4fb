"""The path being recorded is sent in pieces: what reaches the scene is the whole line, and each
new point costs one bounded message instead of the whole line again."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
import viser

from studio.app.drawing import segments
from studio.app.live_line import LiveLine


@pytest.fixture()
def server() -> Iterator[viser.ViserServer]:
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    yield server
    server.stop()


def _spy(server: viser.ViserServer) -> list[tuple[str, np.ndarray]]:
    """Records every add_line_segments call on the real scene, then makes it."""
    sent: list[tuple[str, np.ndarray]] = []
    add = server.scene.add_line_segments

    def recording_add(name, points, *args, **kwargs):
        sent.append((name, np.array(points)))
        return add(name, points, *args, **kwargs)

    server.scene.add_line_segments = recording_add  # type: ignore[method-assign]
    return sent


def test_the_pieces_on_screen_are_the_whole_line_and_each_point_sends_one_bounded_piece(server):
    sent = _spy(server)
    line = LiveLine(server.scene, "/live", piece=8)
    rng = np.random.default_rng(0)
    points = np.cumsum(rng.normal(0.0, 0.01, (100, 3)), axis=0)
    assert not line.add(points[0])  # one point is no line yet
    for p in points[1:]:
        assert line.add(p)
    assert len(sent) == 99  # one message a point
    assert max(len(s) for _, s in sent) <= 7  # a piece of 8 points: 7 segments at most
    latest = dict(sent)  # what each node shows now
    shown = np.concatenate([latest[f"/live/{k}"] for k in range(len(latest))])
    np.testing.assert_array_equal(shown, segments(points[None]))
    for k in range(len(latest)):
        assert server.scene.get_handle_by_name(f"/live/{k}") is not None


def test_a_still_gizmo_sends_nothing_and_clear_removes_every_piece(server):
    sent = _spy(server)
    line = LiveLine(server.scene, "/live", piece=4)
    for p in ([0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.0, 0.0], [0.1, 0.00005, 0.0]):
        line.add(np.array(p))
    assert len(sent) == 1  # the repeated and the 50 µm samples are the gizmo standing still
    for x in np.linspace(0.2, 1.0, 9):
        line.add(np.array([x, 0.0, 0.0]))
    pieces = {name for name, _ in sent}
    assert len(pieces) == 4  # 11 points in pieces of 4 sharing their ends: 0-3, 3-6, 6-9, 9-10
    line.clear()
    assert all(server.scene.get_handle_by_name(name) is None for name in pieces)
    assert line.points == []


def test_a_long_recording_sends_a_small_fraction_of_resending_the_whole_line(server):
    sent = _spy(server)
    line = LiveLine(server.scene, "/live")
    for x in np.linspace(0.0, 1.0, 400):  # 20 s at 20 Hz
        line.add(np.array([x, 0.0, 0.2]))
    whole_line_each_time = sum(range(1, 400))  # segments sent re-sending everything per sample
    # pieces of 32 points: about 16 segments a sample on average, against 200
    assert sum(len(s) for _, s in sent) < 0.1 * whole_line_each_time


def test_a_piece_holds_two_points_at_least(server):
    with pytest.raises(ValueError, match="at least 2"):
        LiveLine(server.scene, "/live", piece=1)
