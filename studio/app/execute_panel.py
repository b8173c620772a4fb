"""The Execute folder: which sample to show and execute, executing h of its actions, eval's
closed-loop rollout, resetting the arm, and the status line that reports on them.

The panel owns the folder's handles; what its buttons do is the studio's, reached through the
small ExecuteActions protocol.
"""

from __future__ import annotations

from typing import Protocol

import viser

from studio.app.drawing import LOWEST


class ExecuteActions(Protocol):
    def execute(self, count: int) -> None: ...
    def rollout(self, chunks: int) -> None: ...
    def reset(self) -> None: ...
    def redraw_preview(self) -> None: ...


class ExecutePanel:
    def __init__(self, gui: viser.GuiApi, rollout_chunks: int, actions: ExecuteActions) -> None:
        """`rollout_chunks`: the most re-plans a rollout may take (the longest episode's)."""
        with gui.add_folder("Execute"):
            self.sample_dropdown = gui.add_dropdown(
                "Sample", (LOWEST, *(str(k) for k in range(1, 17)))
            )
            self.execute_steps = gui.add_slider("actions to execute h", 1, 16, 1, 8)
            self.execute_button = gui.add_button("Execute chosen sample")
            self.rollout_chunks = gui.add_slider("rollout chunks", 1, rollout_chunks, 1, 6)
            self.rollout_button = gui.add_button(
                "Closed-loop rollout",
                hint="resets the world to the scene's start, then runs eval's planner",
            )
            self.reset_button = gui.add_button("Reset arm")
            self.status = gui.add_markdown("Ready.")
        self.sample_dropdown.on_update(lambda _: actions.redraw_preview())
        self.execute_button.on_click(lambda _: actions.execute(int(self.execute_steps.value)))
        self.rollout_button.on_click(lambda _: actions.rollout(int(self.rollout_chunks.value)))
        self.reset_button.on_click(lambda _: actions.reset())

    def set_busy(self, busy: bool) -> None:
        """While the arm moves, what would disturb it is disabled."""
        for handle in (self.execute_button, self.rollout_button, self.reset_button):
            handle.disabled = busy
