"""A worker thread where only the latest request is computed.

viser runs GUI callbacks on a thread pool, concurrently and out of order; heavy work (sampling,
rollouts) goes here instead. A request with a key replaces the waiting request of the same key
(a preview replaces a stale preview), so while a slider is dragged no queue builds up: the worker
finishes what it is doing, then takes the newest one. Requests without a key (execute, load a
scene) are never dropped; all run in the order they were first submitted. A request that raises
does not stop the worker; `on_error` hears of it (the studio shows it), and `last_error` keeps
its traceback.
"""

from __future__ import annotations

import itertools
import logging
import threading
import traceback
from collections.abc import Callable, Hashable
from typing import Any

Job = tuple[Callable[[], Any], Callable[[Any], None] | None]
log = logging.getLogger(__name__)


class LatestWorker:
    def __init__(
        self,
        name: str = "studio-worker",
        on_error: Callable[[Exception], None] | None = None,
    ) -> None:
        self.on_error = on_error
        self._condition = threading.Condition()
        self._pending: dict[Hashable, Job] = {}  # insertion-ordered
        self._unique = itertools.count()
        self._busy = False
        self._stopped = False
        self.completed = 0  # requests computed
        self.dropped = 0  # requests replaced before they started
        self.last_error: str | None = None
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def submit(
        self,
        job: Callable[[], Any],
        done: Callable[[Any], None] | None = None,
        key: Hashable | None = None,
    ) -> None:
        with self._condition:
            if key is None:
                key = ("unique", next(self._unique))
            elif key in self._pending:
                self.dropped += 1
            self._pending[key] = (job, done)
            self._condition.notify()

    def idle(self) -> bool:
        with self._condition:
            return not self._pending and not self._busy

    def wait_idle(self, timeout: float = 30.0) -> bool:
        with self._condition:
            return self._condition.wait_for(lambda: not self._pending and not self._busy, timeout)

    def stop(self) -> None:
        with self._condition:
            self._stopped = True
            self._condition.notify_all()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        while True:
            with self._condition:
                self._condition.wait_for(lambda: bool(self._pending) or self._stopped)
                if self._stopped:
                    return
                first = next(iter(self._pending))
                job, done = self._pending.pop(first)
                self._busy = True
            try:
                result = job()
                if done is not None:
                    done(result)
                self.last_error = None
            except Exception as error:  # a failed request must not kill the worker
                self.last_error = traceback.format_exc()
                log.error("%s: a request failed\n%s", self._thread.name, self.last_error)
                if self.on_error is not None:
                    try:
                        self.on_error(error)
                    except Exception:  # the report itself failed: keep the worker alive
                        log.exception("%s: on_error failed", self._thread.name)
            finally:
                with self._condition:
                    self._busy = False
                    self.completed += 1
                    self._condition.notify_all()
