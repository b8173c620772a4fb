"""The thin part of drawing a preview: what drawing.py computed, pushed to the scene and to the
Watch and Views folders' handles.

One drawing at a time: the worker (a new preview) and GUI callbacks (a slider) both draw, so
each push takes `lock`, which a caller takes before server.atomic(), never inside it.
"""

from __future__ import annotations

import threading

import viser

from studio.app.drawing import (
    CHOSEN_COLOUR,
    UNGUIDED_COLOUR,
    PreviewDrawing,
    SampleDrawing,
    StepDrawing,
)
from studio.app.views import EnergyPlot, SphereView
from studio.app.views_panel import ViewsPanel
from studio.app.watch_panel import WatchPanel


class PreviewPainter:
    def __init__(self, scene: viser.SceneApi, watch: WatchPanel, views: ViewsPanel) -> None:
        self.scene, self.watch, self.views = scene, watch, views
        self.lock = threading.RLock()
        self._arrow_nodes: set[str] = set()  # the terms whose arrows are on screen
        self.painted = 0  # previews drawn so far

    def paint(self, drawing: PreviewDrawing) -> None:
        """All of one preview's drawing."""
        with self.lock:
            self.watch.fit_steps(drawing.steps)
            self.paint_step(drawing.step)
            sample = drawing.sample
            self.scene.add_line_segments(
                "/traj/chosen", sample.chosen, CHOSEN_COLOUR, thickness=0.006
            )
            self.paint_ghost(sample)
            self.paint_spheres(sample.spheres)
            self.paint_candidates(sample)
            self.watch.energy_text.content = drawing.energy_text
            # last, and different every time: a browser sees the whole preview arrive with it
            self.painted += 1
            self.watch.preview_text.content = f"Preview {self.painted}: {drawing.timing_text}"

    def paint_step(self, step: StepDrawing) -> None:
        """One denoising step: paths, every term's arrows and the total's, the energy plot."""
        with self.lock:
            scene = self.scene
            scene.add_line_segments(
                "/traj/guided", step.guided, step.guided_colours, thickness=0.004
            )
            scene.add_line_segments(
                "/traj/unguided", step.unguided, UNGUIDED_COLOUR, thickness=0.003
            )
            for name, (points, colour) in step.arrows.items():
                scene.add_arrows(
                    f"/arrows/{name}",
                    points,
                    colour,
                    shaft_radius=0.002,
                    head_radius=0.005,
                    head_length=0.01,
                )
            self.views.draw_total(scene, step.total)
            self.paint_plot(step.plot)
            self.remove_arrows(self._arrow_nodes - set(step.arrows))
            self._arrow_nodes = set(step.arrows)

    def paint_ghost(self, sample: SampleDrawing) -> None:
        with self.lock:
            self.watch.ghost.update_cfg(sample.ghost)

    def paint_spheres(self, spheres: SphereView | None) -> None:
        with self.lock:
            self.views.draw_spheres(self.scene, spheres)

    def paint_candidates(self, sample: SampleDrawing) -> None:
        with self.lock:
            self.views.draw_candidates(self.scene, sample.candidates, sample.picked)

    def paint_plot(self, plot: EnergyPlot) -> None:
        with self.lock:
            self.watch.show_energy_plot(plot)

    def remove_arrows(self, names: set[str] | None = None) -> None:
        """The arrows of terms gone from the guidance (a deleted field, an import, a new scene);
        all of them when `names` is None."""
        with self.lock:
            names = set(self._arrow_nodes) if names is None else names
            for name in names:
                self.scene.remove_by_name(f"/arrows/{name}")
            self._arrow_nodes -= names
