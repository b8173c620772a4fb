"""Fixtures shared by the studio's test files (tests/conftest.py's apply here too)."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
import torch
from studio_fixtures import running_studio


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """Tiny batched solves and rollouts run several times faster on one thread than on several
    contended ones; a module opts in with pytestmark = pytest.mark.usefixtures(...)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def app(tmp_path_factory) -> Iterator[Any]:
    """A studio on the bundled policy for each test file that asks for it, shared by that file's
    few tests, each leaving it as it found it (a file that needs another defines its own)."""
    from studio.policies.checkpoint import load_policy

    folder = tmp_path_factory.mktemp("studio")
    with running_studio(load_policy(), folder / "session.json") as studio:
        yield studio
