"""GUI callbacks whose failures reach the page, and sliders whose typed values are clamped first.

viser runs a callback on its thread pool and prints what it raises on the server's stderr: the page
hears nothing. Every callback of the studio is registered through `guarded`, which reports a
failure in every tab (a notification naming what failed, and the status line through Notify).

A slider's number box sends the value typed into it (500 into λ collision's [0, 100]) on Enter and
clamps it only on blur, so a callback would see it out of range. `on_number` puts the value into
the handle's [min, max] before its callback runs: an out-of-range value is clamped, written back
to every tab (which runs the callbacks again, with the clamped value) and reported.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from typing import Any

from studio.app.hooks import Notify

Callback = Callable[[Any], None]
log = logging.getLogger(__name__)


def guarded(notify: Notify, what: str, callback: Callback) -> Callback:
    """`callback` as a GUI callback: what it raises is logged and reported in every tab, as
    "`what` failed" with the error's type and message."""

    def run(event: Any) -> None:
        try:
            callback(event)
        except Exception as error:  # a GUI callback's failure must reach the page
            log.exception("%s failed", what)
            notify(f"{what} failed", f"{type(error).__name__}: {error}", error=True)

    return run


def on_number(handle: Any, notify: Notify, callback: Callback | None = None) -> None:
    """Registers `callback(event)` on a slider or number `handle`, called only with its value
    inside [handle.min, handle.max] (a bound of None is none): a value outside is clamped and
    written back (its callbacks, this one too, run again with it), with a notification; a value
    that is not a finite number gives way to the last good one."""
    label = handle.label
    last = [handle.value]

    def update(event: Any) -> None:
        value = handle.value
        low, high = handle.min, handle.max
        fixed = value
        if not math.isfinite(value):
            fixed = last[0]
        elif low is not None and value < low:
            fixed = low
        elif high is not None and value > high:
            fixed = high
        if fixed != value:
            shown = f"[{low:g}, {high:g}]" if low is not None and high is not None else "range"
            notify(label, f"{value:g} is outside {shown}; set to {fixed:g}")
            handle.value = fixed  # runs the callbacks again, with the clamped value
            return
        last[0] = value
        if callback is not None:
            callback(event)

    handle.on_update(guarded(notify, label, update))
