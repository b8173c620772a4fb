"""Fixtures every test of the library gets.

(The same as tests/studio/conftest.py's: a conftest in tests/ itself would put tests/ on sys.path,
where tests/energies/ would then shadow the installed energies package.)"""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest
import torch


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
