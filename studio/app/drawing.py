"""Drawing a preview: paths, gradient arrows, the picked sample, its ghost, the energy plot."""

from __future__ import annotations

import threading
import time
from typing import Any

import numpy as np

from studio.app.core import StudioCore
from studio.app.preview import Preview

TERM_COLOURS = {"collision": (230, 60, 60), "attractor": (60, 200, 90), "demo": (70, 120, 240)}
ARROW_SCALE = 0.02  # metres of arrow per unit of gradient, before the cap
ARROW_MAX = 0.08


def term_colour(name: str) -> tuple[int, int, int]:
    if name == "collision":
        return TERM_COLOURS["collision"]
    if name.startswith("demo"):
        return TERM_COLOURS["demo"]
    if name.endswith(":orientation"):
        return (240, 190, 40)
    return TERM_COLOURS["attractor"]


def segments(paths: np.ndarray) -> np.ndarray:
    """(B, H, 3) polylines -> (B·(H−1), 2, 3) segments."""
    return np.stack([paths[:, :-1], paths[:, 1:]], axis=2).reshape(-1, 2, 3)


class DrawingMixin(StudioCore):
    step_slider: Any
    ghost_slider: Any
    sample_dropdown: Any
    energy_plot: Any
    energy_text: Any
    ghost: Any
    previews: int
    last_sent: float
    _draw_lock: threading.RLock  # taken before server.atomic(), never inside it
    _arrow_nodes: set[str]
    play_button: Any
    _playing: threading.Event  # set while Play walks the step slider
    play_delay: float  # seconds per denoising step while playing

    def _draw_preview(self) -> None:
        preview = self.preview
        if preview is None:
            return
        steps = len(preview.taus)
        with self._draw_lock, self.server.atomic():
            self.step_slider.max = max(0, steps - 1)
            if self.step_slider.value > steps - 1:
                self.step_slider.value = steps - 1
            self._draw_step(preview)
            final = preview.final_paths
            scene = self.server.scene
            picked = self.picked(preview)
            scene.add_line_segments(
                "/traj/chosen",
                segments(final[picked][None]),
                (255, 220, 0),
                thickness=0.006,
            )
            self._draw_ghost(preview)
            x = np.arange(steps, dtype=np.float64)
            series = [{"label": "step"}]
            data = [x]
            for name, values in preview.energies.items():
                r, g, b = term_colour(name)
                series.append({"label": name, "stroke": f"#{r:02x}{g:02x}{b:02x}"})
                data.append(values.astype(np.float64))
            if len(data) == 1:
                data.append(np.zeros(steps))
                series.append({"label": "energy", "stroke": "gray"})
            self.energy_plot.data = tuple(data)
            self.energy_plot.series = tuple(series)  # type: ignore[assignment]
            lines = [
                f"{name}: {values[-1]:.3g} (λ·L {preview.weights.get(name, 0.0) * values[-1]:.3g})"
                for name, values in preview.energies.items()
            ]
            self.energy_text.content = "Energies L, unweighted (chosen sample, last step): " + (
                ", ".join(lines) or "none"
            )
        self.previews += 1
        self.last_sent = time.perf_counter()
        self._draw_shell()

    def picked(self, preview: Preview) -> int:
        """The sample to show and execute: the one chosen in the GUI, else the lowest energy."""
        choice = self.sample_dropdown.value
        if choice.isdigit() and int(choice) <= len(preview.chunks):
            return int(choice) - 1
        return preview.chosen

    def _draw_ghost(self, preview: Preview | None = None) -> None:
        """The picked sample's arm at one waypoint of its path (the slider walks along it)."""
        preview = preview or self.preview
        if preview is None:
            return
        chunk = preview.chunks[self.picked(preview)]
        k = int(min(self.ghost_slider.value, len(chunk))) - 1
        self.ghost.update_cfg(np.concatenate([chunk[k, :7], [chunk[k, 7]]]))

    def _draw_step(self, preview: Preview | None = None) -> None:
        with self._draw_lock:  # the step slider and the worker both draw
            preview = preview or self.preview
            if preview is not None:
                self._draw_step_of(preview)

    def _draw_step_of(self, preview: Preview) -> None:
        k = int(min(self.step_slider.value, len(preview.taus) - 1))
        scene = self.server.scene
        guided = preview.guided_paths[k]
        colours = np.array([[40, 170, 255], [160, 90, 255], [40, 220, 170], [255, 140, 60]])
        seg = segments(guided)
        per = guided.shape[1] - 1
        seg_colours = np.repeat(colours[np.arange(len(guided)) % len(colours)], per, axis=0)
        scene.add_line_segments(
            "/traj/guided", seg, seg_colours[:, None, :].repeat(2, 1), thickness=0.004
        )
        scene.add_line_segments(
            "/traj/unguided", segments(preview.unguided_paths[k]), (150, 150, 150), thickness=0.003
        )
        for name, gradient in preview.gradients.items():
            g = -gradient[k].reshape(-1, 3)  # the descent direction: where the term pushes
            length = np.linalg.norm(g, axis=1, keepdims=True)
            scaled = g * np.minimum(ARROW_SCALE, ARROW_MAX / np.maximum(length, 1e-12))
            start = guided.reshape(-1, 3)
            points = np.stack([start, start + scaled], axis=1)
            scene.add_arrows(
                f"/arrows/{name}",
                points,
                term_colour(name),
                shaft_radius=0.002,
                head_radius=0.005,
                head_length=0.01,
            )
        self._remove_arrows(self._arrow_nodes - set(preview.gradients))
        self._arrow_nodes = set(preview.gradients)

    def _remove_arrows(self, names: set[str]) -> None:
        """The arrows of terms gone from the guidance (a deleted field, an import, a new scene)."""
        with self._draw_lock:
            for name in names:
                self.server.scene.remove_by_name(f"/arrows/{name}")
            self._arrow_nodes -= names

    def toggle_play(self) -> None:
        """Play walks the step slider over the denoising steps; pressed again, it pauses there."""
        if self._playing.is_set():
            self._playing.clear()
            return
        self._playing.set()
        threading.Thread(target=self._play, daemon=True).start()

    def _play(self) -> None:
        self.play_button.label = "Pause"
        try:
            preview = self.preview
            if preview is None:
                return
            start = int(self.step_slider.value) + 1
            if start >= len(preview.taus):
                start = 0  # at the end: play again from the first step
            for k in range(start, len(preview.taus)):
                if not self._playing.is_set():
                    break
                self.step_slider.value = k  # its on_update redraws that step
                time.sleep(self.play_delay)
        finally:
            self._playing.clear()
            self.play_button.label = "Play"
