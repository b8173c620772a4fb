"""What a panel may ask of the studio, as small callable types (no viser, no world)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol

Job = Callable[[], object]
Submit = Callable[[Job], None]  # runs a job on the studio's worker (which owns the world)


class Notify(Protocol):
    def __call__(self, title: str, body: str, error: bool = False) -> None:
        """A notification in every open tab; an error also becomes the studio's report."""
        ...
