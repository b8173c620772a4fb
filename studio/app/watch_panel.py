"""The Watch folder: the denoising step shown (and Play, which walks it), the ghost arm at one
waypoint of the picked sample, and the energies (a line and a plot).

The panel owns the folder's handles and the ghost arm's mesh; what a step or a waypoint shows is
drawn elsewhere (drawing.py computes it, painter.py pushes it): the panel is told how to redraw.
"""

from __future__ import annotations

import threading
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
        self._stop: threading.Event | None = None  # the running walk's; set by Pause
        self._player: threading.Thread | None = None  # the running walk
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
        """Play walks the step slider over the denoising steps; pressed again, it pauses there
        at once (the walk's wait between steps ends when Pause is pressed)."""
        if self._stop is not None and not self._stop.is_set():
            self._stop.set()
            return
        stop = threading.Event()
        self._stop = stop
        self.play_button.label = "Pause"
        self._player = threading.Thread(target=self._play, args=(stop,), daemon=True)
        self._player.start()

    def wait_stopped(self, timeout: float) -> bool:
        """Whether the walk Play started has ended (paused or at the last step) within `timeout`
        s; the label is "Play" again by then."""
        player = self._player
        if player is not None:
            player.join(timeout)
        return player is None or not player.is_alive()

    def _play(self, stop: threading.Event) -> None:
        try:
            preview = self.preview()
            if preview is None:
                return
            start = int(self.step_slider.value) + 1
            if start >= len(preview.taus):
                start = 0  # at the end: play again from the first step
            for k in range(start, len(preview.taus)):
                if stop.is_set():
                    break
                self.step_slider.value = k  # its on_update redraws that step
                stop.wait(self.play_delay)
        finally:
            stop.set()
            if self._stop is stop:  # not a walk started after this one was paused
                self.play_button.label = "Play"
