"""Every open tab ends showing the server's value of an input that several tabs edited.

viser sends an edit to every tab but the one it came from. When two tabs edit one slider, a
lagging tab can receive the other tab's earlier values after its own last edit and keep showing
them, while the server holds its edit (seen in the three-tab browser test: the last tab to edit
showed 2.56 while the server and the other tabs held 1.58). So once an input has had no edit for
`quiet_s`, its value goes once more to every tab, the editing one included.

The window must outlast the longest pause between a dragging tab's own sends, or the re-sent value
(older than the thumb) pulls the thumb back and the keys pressed since are lost. A tab sends a
drag's values from a timer, and a busy page runs its timers after input and frames, so a page
drawing on the CPU can go most of a second without sending while keys keep arriving.

This is the studio's one use of viser's private parts (a GuiUpdateMessage queued on the handle's
websocket interface): viser has no public call that sends a value a tab may already hold.
tests/studio/test_tab_sync.py fails if that path changes.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Protocol

from viser._messages import GuiUpdateMessage

QUIET_S = 2.0  # s


class Cancellable(Protocol):
    def cancel(self) -> None: ...


def daemon_timer(seconds: float, call: Callable[[], None]) -> Cancellable:
    """`call` after `seconds` on a daemon thread, unless cancelled first."""
    timer = threading.Timer(seconds, call)
    timer.daemon = True
    timer.start()
    return timer


class TabSync:
    def __init__(
        self,
        quiet_s: float = QUIET_S,
        start_timer: Callable[[float, Callable[[], None]], Cancellable] = daemon_timer,
    ) -> None:
        """`start_timer(seconds, call)`: the quiet window's clock (a test passes one it fires)."""
        self.quiet_s = quiet_s
        self._start_timer = start_timer
        self._lock = threading.Lock()
        self._sent_changed = threading.Condition(self._lock)
        self._edited: dict[str, Any] = {}  # uuid -> handle, edited since the last send
        self._timer: Cancellable | None = None
        self.sent = 0  # values re-sent so far (for tests)

    def watch(self, *handles: Any) -> None:
        for handle in handles:
            handle.on_update(lambda _, handle=handle: self._edited_now(handle))

    def _edited_now(self, handle: Any) -> None:
        with self._lock:
            self._edited[handle._impl.uuid] = handle
            if self._timer is not None:
                self._timer.cancel()
            self._timer = self._start_timer(self.quiet_s, self._send)

    def _send(self) -> None:
        with self._lock:
            handles, self._edited, self._timer = list(self._edited.values()), {}, None
        for handle in handles:
            # handle.value = v sends nothing when v is the server's value already, and an edit's
            # broadcast skips its own tab: the message is queued by hand, for every tab.
            impl = handle._impl
            impl.gui_api._websock_interface.queue_message(
                GuiUpdateMessage(impl.uuid, {"value": impl.value})
            )
            with self._sent_changed:
                self.sent += 1
                self._sent_changed.notify_all()

    def wait_sent(self, count: int, timeout: float) -> bool:
        """Whether `count` values have been re-sent within `timeout` s."""
        with self._sent_changed:
            return self._sent_changed.wait_for(lambda: self.sent >= count, timeout)

    def close(self) -> None:
        with self._lock:
            if self._timer is not None:
                self._timer.cancel()
            self._timer = None
