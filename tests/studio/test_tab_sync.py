"""TabSync re-sends an input's value once, after the edits stop (the browser test checks tabs)."""

from __future__ import annotations

import time

import viser

from studio.app.tab_sync import TabSync


def test_a_burst_of_edits_is_resent_once_after_it_stops():
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        slider = server.gui.add_slider("λ", 0.0, 10.0, 0.01, 1.0)
        other = server.gui.add_slider("d", 0.0, 1.0, 0.01, 0.5)
        sync = TabSync(quiet_s=0.2)
        sync.watch(slider, other)
        for k in range(20):  # an edit every 20 ms: never quiet for 0.2 s
            slider.value = 1.0 + 0.01 * (k + 1)
            if k == 10:
                other.value = 0.7
            time.sleep(0.02)
            assert sync.sent == 0
        time.sleep(0.5)
        assert sync.sent == 2  # each edited input once
        slider.value = 2.0
        time.sleep(0.5)
        assert sync.sent == 3
        sync.close()
    finally:
        server.stop()
