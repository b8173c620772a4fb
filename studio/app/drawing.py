"""Drawing a preview: paths, gradient arrows, the picked sample, its ghost, the energy plot."""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from studio.app.core import StudioCore
from studio.app.preview import Preview
from studio.app.state import Session
from studio.app.views import (
    PLOT_SCALES,
    arm_sphere_view,
    arrow_points,
    candidate_segments,
    energy_plot,
    field_slice,
    ghost_sphere_view,
    term_colour,
    total_gradient,
)
from studio.app.views_panel import SPHERES_AT, ViewsPanel


def segments(paths: np.ndarray) -> np.ndarray:
    """(B, H, 3) polylines -> (B·(H−1), 2, 3) segments."""
    return np.stack([paths[:, :-1], paths[:, 1:]], axis=2).reshape(-1, 2, 3)


ACTIVE_PATH_COLOUR, PATH_COLOUR = (70, 120, 240), (150, 160, 190)


@dataclass(frozen=True)
class PathLines:
    paths: dict[str, tuple[np.ndarray, tuple[int, int, int]]]  # name -> (segments, colour)
    live: np.ndarray | None  # the segments of the path being recorded or drawn, if any


def path_lines(session: Session, live: np.ndarray | None = None) -> PathLines:
    """The session's wrist paths as segments, the active one in its own colour, and `live`
    (N, 3), the path being made, when it has two points or more."""
    paths = {
        name: (
            segments(np.array(track.positions)[None]),
            ACTIVE_PATH_COLOUR if name == session.active_path else PATH_COLOUR,
        )
        for name, track in session.paths.items()
    }
    shown = segments(live[None]) if live is not None and len(live) > 1 else None
    return PathLines(paths, shown)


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
    views: ViewsPanel
    arm_spheres: Any  # SphereView of the arm as it stands (after each preview), or None
    _field_cache: tuple[Any, Any] | None  # (key, the field the last preview used)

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
            self._draw_ghost(preview)  # and the spheres at the ghost's pose
            if self.views.spheres_at.value == SPHERES_AT[1]:
                self._draw_spheres(preview)
            self.views.draw_candidates(scene, candidate_segments(preview, picked), picked)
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
        if self.views.show_slice.value:  # the field may have changed with the preview
            self._draw_slice()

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
        if self.views.spheres_at.value == SPHERES_AT[0]:
            self._draw_spheres(preview)

    def _draw_spheres(self, preview: Preview | None = None) -> None:
        """The collision spheres at the ghost's pose (the picked sample's waypoint) or the arm's."""
        preview = preview or self.preview
        if self.views.spheres_at.value == SPHERES_AT[1]:
            view = self.arm_spheres
        elif preview is not None:
            waypoint = int(min(self.ghost_slider.value, len(preview.chunks[0]))) - 1
            view = ghost_sphere_view(preview, self.picked(preview), waypoint)
        else:
            view = None
        with self._draw_lock:
            self.views.draw_spheres(self.server.scene, view)

    def _wire_views(self) -> None:
        v = self.views
        v.show_spheres.on_update(lambda _: self._draw_spheres())
        v.spheres_at.on_update(lambda _: self._draw_spheres())
        v.show_total.on_update(lambda _: self._draw_step())
        v.plot_weighted.on_update(lambda _: self._draw_energy_plot())
        v.show_slice.on_update(lambda _: self.request_slice())
        v.slice_axis.on_update(lambda _: self.request_slice())
        v.slice_position.on_update(lambda _: self.request_slice())
        v.show_candidates.on_update(lambda _: self._draw_candidates())

    def _draw_energy_plot(self, preview: Preview | None = None) -> None:
        """The energy plot, weighted or not, with its marker at the step slider's step."""
        preview = preview or self.preview
        if preview is None:
            return
        weighted = bool(self.views.plot_weighted.value)
        plot = energy_plot(preview, int(self.step_slider.value), weighted)
        with self._draw_lock:
            self.energy_plot.scales = PLOT_SCALES
            self.energy_plot.data = plot.data
            self.energy_plot.series = plot.series  # type: ignore[assignment]
            self.energy_plot.title = plot.title

    def _draw_candidates(self) -> None:
        preview = self.preview
        if preview is not None:
            picked = self.picked(preview)
            with self._draw_lock:
                self.views.draw_candidates(
                    self.server.scene, candidate_segments(preview, picked), picked
                )

    def request_slice(self) -> None:
        """The slice queries the field (torch): on the worker, the newest request winning."""
        self.worker.submit(self._draw_slice, key="slice")

    def _draw_slice(self) -> None:
        view = None
        cache = self._field_cache
        box = self.session.field
        self.views.set_box(box.lower, box.upper)  # an import may have changed it; fits the slider
        if self.views.show_slice.value and cache is not None:
            top = 2.0 * self.session.knobs.barrier
            position = float(self.views.slice_position.value)
            view = field_slice(cache[1], box.lower, box.upper, self.views.axis, position, top)
        with self._draw_lock:
            self.views.draw_slice(self.server.scene, view)

    def _set_arm_spheres(self, robot: Any, q: np.ndarray, finger: float) -> None:
        """The spheres of the arm as it stands now (shown when "Spheres at" says current arm)."""
        self.arm_spheres = arm_sphere_view(robot, q, finger)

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
        start = guided.reshape(-1, 3)
        for name, gradient in preview.gradients.items():
            scene.add_arrows(
                f"/arrows/{name}",
                arrow_points(start, gradient[k]),  # the descent direction: where the term pushes
                term_colour(name),
                shaft_radius=0.002,
                head_radius=0.005,
                head_length=0.01,
            )
        self.views.draw_total(scene, start, total_gradient(preview)[k])
        self._draw_energy_plot(preview)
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
