"""The Watch folder: the denoising step shown (and Play, which walks it), the ghost arm at one
waypoint of the picked sample, and the energies (a line and a plot).

The panel owns the folder's handles and the ghost arm's mesh; what a step or a waypoint shows is
drawn elsewhere (drawing.py computes it, painter.py pushes it): the panel is told how to redraw.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import viser
from viser.extras import ViserUrdf

from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.preview import Preview
from studio.app.views import PLOT_SCALES, EnergyPlot


class WatchPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        ghost: ViserUrdf,
        steps: int,
        preview: Callable[[], Preview | None],
        redraw_step: Callable[[], None],
        redraw_ghost: Callable[[], None],
        notify: Notify,
    ) -> None:
        """`ghost`: the ghost arm's mesh; `steps`: the session's denoising steps; `preview`: the
        latest preview; `redraw_step`, `redraw_ghost`: draw the step, the ghost, as they are set;
        `notify`: what failed, a typed value clamped."""
        self.ghost, self.preview = ghost, preview
        self.play_delay = 0.25  # seconds per denoising step while Play walks the step slider
        self._playing = threading.Event()  # set while Play walks the step slider
        last = max(0, steps - 1)
        with gui.add_folder("Watch"):
            self.step_slider = gui.add_slider("denoising step", 0, last, 1, last)
            self.play_button = gui.add_button("Play")
            self.ghost_slider = gui.add_slider("ghost at waypoint", 1, 16, 1, 16)
            # Hiding the ghost spares a software-WebGL browser a second arm to draw.
            self.ghost_toggle = gui.add_checkbox("Show ghost arm", True)
            self.energy_text = gui.add_markdown("Energies: —")
            self.preview_text = gui.add_markdown("Preview: —")  # its number and its cost
            self.energy_plot = gui.add_uplot(
                (np.zeros(1), np.zeros(1)),
                ({"label": "step"}, {"label": "energy", "stroke": "red"}),
                title="chosen sample's unweighted energy L per step",
                scales={"x": {"time": False}},  # type: ignore[dict-item]
                aspect=1.6,
            )
        on_number(self.step_slider, notify, lambda _: redraw_step())
        on_number(self.ghost_slider, notify, lambda _: redraw_ghost())
        self.ghost_toggle.on_update(
            guarded(notify, "Ghost arm", lambda _: self.show_ghost(bool(self.ghost_toggle.value)))
        )
        self.play_button.on_click(guarded(notify, "Play", lambda _: self.toggle_play()))

    def fit_steps(self, steps: int) -> None:
        """The step slider spans a preview of `steps` denoising steps, its value kept inside."""
        self.step_slider.max = max(0, steps - 1)
        if self.step_slider.value > steps - 1:
            self.step_slider.value = steps - 1

    def show_ghost(self, visible: bool) -> None:
        self.ghost.show_collision = visible  # the ghost is its collision meshes
        if self.ghost_toggle.value != visible:
            self.ghost_toggle.value = visible

    def show_energy_plot(self, plot: EnergyPlot) -> None:
        self.energy_plot.scales = PLOT_SCALES
        self.energy_plot.data = plot.data
        self.energy_plot.series = plot.series  # type: ignore[assignment]
        self.energy_plot.title = plot.title

    # ------------------------------------------------------------------------- play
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
            preview = self.preview()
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
