"""What every part of the studio shares: the session, the server, the worker and the plumbing.

StudioApp is put together from this core and three mixins (fields, wrist paths, preview drawing),
each in its own file; the attributes they use are declared here so each part reads on its own.
"""

from __future__ import annotations

import threading
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import viser

from studio.app.preview import Preview
from studio.app.state import Session
from studio.app.store import SessionStore
from studio.app.worker import LatestWorker
from studio.world import World


class StudioCore:
    server: viser.ViserServer
    policy: Any
    store: SessionStore
    lock: threading.RLock  # the store's
    worker: LatestWorker
    world: World | None  # owned by the worker thread
    cloud: np.ndarray  # (N, 3) what the field is built from
    cloud_ids: np.ndarray | None  # body id per cloud point (captured scenes only)
    preview: Preview | None
    report: str
    notices: deque[tuple[str, str, bool]]  # (title, body, error) of the latest notifications

    def _run(self, job: Any) -> None:
        self.worker.submit(job)

    def request_preview(self) -> None:
        self.worker.submit(self._compute_and_draw, key="preview")

    def _compute_and_draw(self) -> None:
        raise NotImplementedError

    def _refresh_gui(self) -> None:
        raise NotImplementedError

    def _draw_shell(self) -> None:
        raise NotImplementedError

    def mark_relevant(self, name: str) -> None:
        raise NotImplementedError

    def notify(self, title: str, body: str, error: bool = False) -> None:
        """A notification in every open tab; errors also become the report."""
        self.notices.append((title, body, error))
        for client in self.server.get_clients().values():
            client.add_notification(
                title, body, color="red" if error else None, auto_close_seconds=8.0
            )
        if error:
            self.report = f"{title}: {body}"

    @property
    def session(self) -> Session:
        return self.store.session

    @property
    def session_path(self) -> Path | None:
        return self.store.path

    def edit(self, **changes: Any) -> None:
        """Change the session, save it and re-sample."""
        self.store.update(**changes)

    def set_knob(self, name: str, value: Any) -> None:
        self.store.set_knob(name, value)
