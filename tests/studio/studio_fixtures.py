"""A studio on its own viser server, for the studio's tests (imported by name, as flow_fixtures)."""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import viser


@contextmanager
def running_studio(
    policy: Any, session_path: Path, idle_timeout: float = 120, **options: Any
) -> Iterator[Any]:
    """A StudioApp on a fresh local server, its first preview done (within `idle_timeout` s);
    closed, then the server stopped, afterwards."""
    from studio.app.app import StudioApp

    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        studio = StudioApp(server, policy, session_path=session_path, **options)
        try:
            assert studio.worker.wait_idle(idle_timeout)
            yield studio
        finally:
            studio.close()
    finally:
        server.stop()


def until(condition: Callable[[], object], timeout: float = 30.0) -> None:
    """Waits for `condition`, which the studio's threads make true: a poll, where the studio has no
    event to wait on."""
    deadline = time.perf_counter() + timeout
    while not condition():
        assert time.perf_counter() < deadline, "the studio did not get there in time"
        time.sleep(0.01)
