"""The Execute folder: which sample to show and execute, executing h of its actions, eval's
closed-loop rollout, resetting the arm, and the status line that reports on them.

The panel owns the folder's handles; what its buttons do is the studio's, reached through the
small ExecuteActions protocol.
"""

from __future__ import annotations

from typing import Protocol

import viser

from studio.app.drawing import LOWEST
from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.ranges import ROLLOUT


class ExecuteActions(Protocol):
    def execute(self, count: int) -> None: ...
    def rollout(self, chunks: int) -> None: ...
    def set_rollout_chunks(self, chunks: int) -> None: ...
    def reset(self) -> None: ...
    def redraw_preview(self) -> None: ...


class ExecutePanel:
    def __init__(
        self, gui: viser.GuiApi, rollout_chunks: int, actions: ExecuteActions, notify: Notify
    ) -> None:
        """`rollout_chunks`: the session's re-plans per rollout (ROLLOUT.high covers the longest
        episode eval runs); `notify`: what failed, a typed value clamped."""
        with gui.add_folder("Execute"):
            self.sample_dropdown = gui.add_dropdown(
                "Sample", (LOWEST, *(str(k) for k in range(1, 17)))
            )
            self.execute_steps = gui.add_slider("actions to execute h", 1, 16, 1, 8)
            self.execute_button = gui.add_button("Execute chosen sample")
            self.rollout_chunks = gui.add_slider(
                ROLLOUT.label,
                ROLLOUT.low,
                ROLLOUT.high,
                ROLLOUT.step,
                ROLLOUT.clamp(rollout_chunks),
                hint=f"re-plans of the rollout; {ROLLOUT.high:g} cover the longest episode",
            )
            self.rollout_button = gui.add_button(
                "Closed-loop rollout",
                hint="resets the world to the scene's start, then runs eval's episode of the "
                "scene seed (omniguide eval --task SCENE --seed SEED)",
            )
            self.reset_button = gui.add_button("Reset arm")
            self.status = gui.add_markdown("Ready.")
        g = notify
        self.sample_dropdown.on_update(guarded(g, "Sample", lambda _: actions.redraw_preview()))
        on_number(self.execute_steps, g)
        on_number(
            self.rollout_chunks,
            g,
            lambda _: actions.set_rollout_chunks(int(self.rollout_chunks.value)),
        )
        self.execute_button.on_click(
            guarded(g, "Execute", lambda _: actions.execute(int(self.execute_steps.value)))
        )
        self.rollout_button.on_click(
            guarded(g, "Rollout", lambda _: actions.rollout(int(self.rollout_chunks.value)))
        )
        self.reset_button.on_click(guarded(g, "Reset", lambda _: actions.reset()))

    def refresh(self, rollout_chunks: int) -> None:
        """The rollout slider shows the session's value (after a restart or an import)."""
        if self.rollout_chunks.value != rollout_chunks:
            self.rollout_chunks.value = rollout_chunks

    def set_busy(self, busy: bool) -> None:
        """While the arm moves, what would disturb it is disabled."""
        for handle in (self.execute_button, self.rollout_button, self.reset_button):
            handle.disabled = busy
