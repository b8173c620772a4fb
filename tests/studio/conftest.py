"""Fixtures shared by the studio's test files.

(Not in tests/conftest.py: that would put tests/ on sys.path, where tests/energies/ would then
shadow the installed energies package as a namespace package.)"""

from __future__ import annotations

import os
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


@pytest.fixture(autouse=True)
def restored_process_state() -> Iterator[None]:
    """Each test leaves torch's thread count, default dtype and grad mode, and the working
    directory, as it found them: the studio and the bench commands set one thread for the
    process, which would slow or change every test after them."""
    threads, dtype, grad, cwd = (
        torch.get_num_threads(),
        torch.get_default_dtype(),
        torch.is_grad_enabled(),
        os.getcwd(),
    )
    yield
    torch.set_num_threads(threads)
    torch.set_default_dtype(dtype)
    torch.set_grad_enabled(grad)
    os.chdir(cwd)
