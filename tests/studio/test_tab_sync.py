"""TabSync re-sends an input's value once, after the edits stop (the browser test checks tabs)."""

from __future__ import annotations

from collections.abc import Callable

import viser

from studio.app.tab_sync import TabSync


class HeldTimer:
    """A quiet-window timer that fires only when the test says, unless cancelled first (as a
    threading.Timer would after its delay): the test decides when the window has passed."""

    def __init__(self, seconds: float, call: Callable[[], None]) -> None:
        self.seconds, self.call, self.cancelled = seconds, call, False

    def cancel(self) -> None:
        self.cancelled = True

    def fire(self) -> None:
        if not self.cancelled:
            self.call()


def test_a_burst_of_edits_is_resent_once_after_it_stops():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    timers: list[HeldTimer] = []

    def start_timer(seconds: float, call: Callable[[], None]) -> HeldTimer:
        timers.append(HeldTimer(seconds, call))
        return timers[-1]

    try:
        slider = server.gui.add_slider("λ", 0.0, 10.0, 0.01, 1.0)
        other = server.gui.add_slider("d", 0.0, 1.0, 0.01, 0.5)
        sync = TabSync(quiet_s=0.2, start_timer=start_timer)
        sync.watch(slider, other)
        sent: list[tuple[str, object]] = []
        interface = slider._impl.gui_api._websock_interface  # the path TabSync sends on
        queue = interface.queue_message
        interface.queue_message = lambda m: (sent.append((m.uuid, m.updates["value"])), queue(m))
        for k in range(20):  # every edit restarts the quiet window: the earlier ones never fire
            slider.value = 1.0 + 0.01 * (k + 1)
            if k == 10:
                other.value = 0.7
            assert all(t.seconds == 0.2 for t in timers)
            assert all(t.cancelled for t in timers[:-1]) and not timers[-1].cancelled
        assert len(timers) == 21 and sync.sent == 0
        sent.clear()  # the edits' own broadcasts went the same way
        for timer in timers:
            timer.fire()
        assert sync.sent == 2  # each edited input once, with the server's value
        assert sorted(sent, key=str) == sorted(
            [(slider._impl.uuid, slider.value), (other._impl.uuid, 0.7)], key=str
        )
        slider.value = 2.0
        sent.clear()
        timers[-1].fire()
        assert sync.sent == 3 and sent == [(slider._impl.uuid, 2.0)]
        other.value = 0.1
        sync.close()  # a closed TabSync sends nothing more
        assert timers[-1].cancelled
    finally:
        server.stop()


def test_the_default_timer_sends_after_the_quiet_window():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        slider = server.gui.add_slider("λ", 0.0, 10.0, 0.01, 1.0)
        sync = TabSync(quiet_s=0.05)
        sync.watch(slider)
        slider.value = 3.0
        assert sync.wait_sent(1, timeout=30)  # the window's own thread sent it
        assert sync.sent == 1
        sync.close()
    finally:
        server.stop()
