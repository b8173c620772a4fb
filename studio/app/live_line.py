"""The wrist path being recorded or drawn, sent to the browser in pieces.

Re-sending the whole line at every gizmo sample makes a recording's traffic grow with its length
(20 samples a second, each one a message with every segment so far). Here the line is split into
scene nodes of at most `piece` points, consecutive pieces sharing their end point so that the line
is continuous: a new point re-sends only the last piece, and a sample where the gizmo did not move
sends nothing.
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from studio.app.drawing import segments

PIECE_POINTS = 32
STILL = 1e-4  # m: a sample this close to the previous point is the gizmo standing still
LIVE_COLOUR = (250, 120, 200)


class LiveLine:
    def __init__(self, scene: viser.SceneApi, root: str, piece: int = PIECE_POINTS) -> None:
        if piece < 2:
            raise ValueError(f"LiveLine piece must hold at least 2 points, got {piece}")
        self.scene, self.root, self.piece = scene, root, piece
        self.points: list[np.ndarray] = []
        self._pieces = 0  # scene nodes sent: root/0 … root/(pieces − 1)
        # the recording thread adds while a GUI callback may clear: one at a time, so a piece
        # being sent is never left behind by a clear
        self._lock = threading.Lock()

    def node(self, k: int) -> str:
        return f"{self.root}/{k}"

    def add(self, point: np.ndarray) -> bool:
        """Appends `point` (3,) unless it repeats the last one; returns whether it sent a piece."""
        point = np.asarray(point, dtype=float)
        with self._lock:
            return self._add(point)

    def _add(self, point: np.ndarray) -> bool:
        if self.points and np.linalg.norm(point - self.points[-1]) <= STILL:
            return False
        self.points.append(point)
        if len(self.points) < 2:
            return False
        # piece k holds points k·(P−1) … k·(P−1) + P − 1: its first point is the last of piece k−1
        k = (len(self.points) - 2) // (self.piece - 1)
        start = k * (self.piece - 1)
        line = np.array(self.points[start:])[None]
        self.scene.add_line_segments(self.node(k), segments(line), LIVE_COLOUR, thickness=0.005)
        self._pieces = max(self._pieces, k + 1)
        return True

    def clear(self) -> None:
        with self._lock:
            for k in range(self._pieces):
                self.scene.remove_by_name(self.node(k))
            self.points, self._pieces = [], 0
