"""Fixtures every test gets: each test, and each file's own fixtures, leave the process as they
found it."""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

import pytest
import torch


@contextmanager
def _process_state_kept() -> Iterator[None]:
    """Puts back torch's thread count, default dtype and grad mode, and the working directory."""
    threads, dtype, grad, cwd = (
        torch.get_num_threads(),
        torch.get_default_dtype(),
        torch.is_grad_enabled(),
        os.getcwd(),
    )
    try:
        yield
    finally:
        torch.set_num_threads(threads)
        torch.set_default_dtype(dtype)
        torch.set_grad_enabled(grad)
        os.chdir(cwd)


# The studio and the bench commands set one torch thread for the whole process, which would slow
# or change every test after them: each test, and each file's own fixtures, leave the process as
# they found it (autouse fixtures are set up before a scope's others, and torn down after).
@pytest.fixture(scope="module", autouse=True)
def restored_process_state_per_file() -> Iterator[None]:
    with _process_state_kept():
        yield


@pytest.fixture(autouse=True)
def restored_process_state() -> Iterator[None]:
    with _process_state_kept():
        yield
