"""The session store: the one Session the studio edits, its file, and who hears of a change.

No viser here: the panels read the session from the store and change it through it; the store
saves each change to the session file (atomically; a change the file could not hold is refused
before it is made) and tells its listeners, in the order they subscribed, while it still holds
its lock, so a change is never seen before its listeners ran (the studio's listener queues the
preview that goes with it).

Threads: viser runs GUI callbacks concurrently; a read-modify-write takes `lock` around both
(`with store.lock: ... store.update(...)`), the lock being re-entrant.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from studio.app.state import Session, open_session, save_session

Listener = Callable[[Session, Session], None]  # (before, after) of one change
log = logging.getLogger(__name__)


class SessionStore:
    def __init__(self, session: Session | None = None, path: str | Path | None = None) -> None:
        self.path = Path(path) if path else None
        self.lock = threading.RLock()
        self._session = session if session is not None else Session()
        self._listeners: list[Listener] = []

    @classmethod
    def open(
        cls,
        path: str | Path | None,
        scenes: Sequence[str],
        scene: str | None = None,
        seed: int | None = None,
        fresh: Callable[[Session], Session] | None = None,
    ) -> SessionStore:
        """The session saved at `path` (a fresh one without a path or a file; an unreadable file
        is set aside and out-of-range values clamped, so the studio always starts), on one of
        `scenes`: a saved scene no longer among them gives way to the default one. `scene` and
        `seed`, asked for on the command line, win over the saved ones. `fresh` makes a fresh
        session's guidance (the config made for its scene and policy), after the scene is set."""
        session = open_session(path) if path else Session()
        # no file now: there was none, or an unreadable one was set aside
        is_fresh = not path or not Path(path).exists()
        if session.scene not in scenes:
            log.warning(
                "%s: no scene %r any more; starting on %r", path, session.scene, Session.scene
            )
            session = replace(session, scene=Session.scene, task_relevant=())
        if scene is not None and scene not in scenes:
            raise ValueError(f"no scene {scene!r}; shipped scenes are {list(scenes)}")
        if scene is not None or seed is not None:
            session = replace(
                session,
                scene=scene if scene is not None else session.scene,
                scene_seed=seed if seed is not None else session.scene_seed,
            )
        if is_fresh and fresh is not None:
            session = fresh(session)
        return cls(session, path)

    @property
    def session(self) -> Session:
        with self.lock:
            return self._session

    def subscribe(self, listener: Listener) -> None:
        """`listener(before, after)` runs after every change, under the store's lock."""
        self._listeners.append(listener)

    def put(self, session: Session) -> None:
        """`session` replaces the whole session (an import); saved, and the listeners told.
        A session that its file could not hold (see save_session) raises ConfigError before
        anything changes: the store keeps the session it had and the file its content."""
        with self.lock:
            if self.path is not None:
                save_session(session, self.path)
            before, self._session = self._session, session
            for listener in self._listeners:
                listener(before, session)

    def update(self, **changes: Any) -> Session:
        """The session with `changes` (Session fields); saved, and the listeners told."""
        with self.lock:
            after = replace(self._session, **changes)
            self.put(after)
            return after

    def set_knob(self, name: str, value: Any) -> None:
        """One slider or switch (a Knobs field) set to `value`."""
        with self.lock:
            self.update(knobs=replace(self._session.knobs, **{name: value}))

    def save(self) -> None:
        """The session to its file, when it has one."""
        if self.path is not None:
            with self.lock:
                save_session(self._session, self.path)
