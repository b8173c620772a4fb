"""Fixtures shared by the studio's test files.

(Not in tests/conftest.py: that would put tests/ on sys.path, where tests/energies/ would then
shadow the installed energies package as a namespace package.)"""

from __future__ import annotations

from collections.abc import Iterator

import pytest
import torch


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """Tiny batched solves and rollouts run several times faster on one thread than on several
    contended ones; a module opts in with pytestmark = pytest.mark.usefixtures(...)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)
