"""The Look-ahead folder: a toggle, the list of each candidate's look-ahead energy, and the
imagined futures drawn in the scene (lookahead_view.py computes them from the planner's choice).

The panel holds the latest view; the worker sets it after each preview and the toggle redraws it,
both under one lock (a callback and the worker may draw at once).
"""

from __future__ import annotations

import threading

import numpy as np
import viser

from studio.app.drawing import segments
from studio.app.hooks import Notify
from studio.app.inputs import guarded
from studio.app.lookahead_view import LookaheadView, energy_colours, lookahead_text

OTHERS, CHOSEN = "/lookahead/others", "/lookahead/chosen"
THIN, THICK = 0.002, 0.006  # line thickness (m): the other candidates, the chosen one


class LookaheadPanel:
    def __init__(self, gui: viser.GuiApi, scene: viser.SceneApi, notify: Notify) -> None:
        self.scene = scene
        self.lock = threading.Lock()
        self.view: LookaheadView | None = None
        self.lines: dict[str, viser.LineSegmentsHandle] = {}  # the paths on screen, by node
        with gui.add_folder("Look-ahead"):
            self.show = gui.add_checkbox(
                "Show look-ahead",
                True,
                hint="each candidate's imagined future, coloured by its look-ahead energy "
                "(green lowest, red highest); the chosen one thick",
            )
            self.text = gui.add_markdown(lookahead_text(None))
        self.show.on_update(guarded(notify, "Show look-ahead", lambda _: self.draw()))

    def set(self, view: LookaheadView | None) -> None:
        """The latest preview's look-ahead (None: nothing to look ahead), listed and drawn."""
        with self.lock:
            self.view = view
        self.draw()

    def draw(self) -> None:
        """The list, and the paths in the scene while the toggle is on."""
        with self.lock:
            view = self.view
            self.text.content = lookahead_text(view)
            lines: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
            if view is not None and self.show.value:
                colours = energy_colours(view.energies)
                others = [g for g in range(len(view.labels)) if g != view.chosen]
                if others:
                    drawn = [segments(view.paths[g]) for g in others]
                    tint = [
                        np.tile(colours[g], (len(drawn[k]), 2, 1)) for k, g in enumerate(others)
                    ]
                    lines[OTHERS] = (np.concatenate(drawn), np.concatenate(tint), THIN)
                chosen = segments(view.paths[view.chosen])
                lines[CHOSEN] = (chosen, np.tile(colours[view.chosen], (len(chosen), 2, 1)), THICK)
            for name in set(self.lines) - set(lines):
                self.lines.pop(name).remove()
            for name, (points, colours, thickness) in lines.items():
                self.lines[name] = self.scene.add_line_segments(
                    name, points, colours, thickness=thickness
                )
