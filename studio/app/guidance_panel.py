"""The Guidance folder: the weights, the barrier, σ_H, the clip, the sampler's switches and the
number of samples, each a slider or a switch over one Knobs field (ranges.py holds the ranges).

The panel owns the folder's handles and sets the session's knobs through the store.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.ranges import KNOB_RANGES, SAMPLES, Range
from studio.app.state import Session
from studio.app.store import SessionStore

INTEGER_KNOBS = ("steps", "candidates", "seed")
SWITCHES = {
    "init_selection": "Initial-noise selection",
    "denoise_guidance": "Denoising guidance",
    "through_policy": "Gradient through the policy",
}


def add_slider(gui: viser.GuiApi, rng: Range, value: float) -> viser.GuiSliderHandle:
    """A slider over `rng` (the one table of ranges), its value clamped into it."""
    return gui.add_slider(rng.label, rng.low, rng.high, rng.step, rng.clamp(value))


class GuidancePanel:
    def __init__(self, gui: viser.GuiApi, store: SessionStore, notify: Notify) -> None:
        """`notify`: a typed value clamped into its slider's range, a change that failed."""
        self.store = store
        session = store.session
        k = session.knobs
        with gui.add_folder("Guidance"):
            self.sliders: dict[str, viser.GuiSliderHandle] = {
                name: add_slider(gui, rng, getattr(k, name)) for name, rng in KNOB_RANGES.items()
            }
            self.switches: dict[str, viser.GuiCheckboxHandle] = {
                name: gui.add_checkbox(label, getattr(k, name)) for name, label in SWITCHES.items()
            }
            self.samples_slider = add_slider(gui, SAMPLES, session.samples)
        for name, handle in self.sliders.items():
            on_number(handle, notify, self._knob_handler(name, integer=name in INTEGER_KNOBS))
        for name, handle in self.switches.items():
            handle.on_update(guarded(notify, handle.label, self._knob_handler(name, boolean=True)))
        on_number(self.samples_slider, notify, lambda _: self._set_samples())

    def inputs(self) -> list[Any]:
        """Every slider and switch of the panel."""
        return [*self.sliders.values(), *self.switches.values(), self.samples_slider]

    def _set_samples(self) -> None:
        self.store.update(samples=int(self.samples_slider.value))

    def _knob_handler(
        self, name: str, integer: bool = False, boolean: bool = False
    ) -> Callable[[Any], None]:
        def handler(event: Any) -> None:
            value = event.target.value
            cast = bool(value) if boolean else int(value) if integer else float(value)
            self.store.set_knob(name, cast)

        return handler

    def refresh(self, session: Session) -> None:
        """The sliders and switches show the session's knobs (after an import or a restart)."""
        for name, handle in self.sliders.items():
            value = getattr(session.knobs, name)
            if handle.value != value:
                handle.value = value
        for name, handle in self.switches.items():
            if handle.value != getattr(session.knobs, name):
                handle.value = getattr(session.knobs, name)
