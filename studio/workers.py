"""Process pools for the commands that run one episode, seed or demonstration per core."""

from __future__ import annotations

import multiprocessing
from multiprocessing.pool import Pool
from typing import Literal

import torch


def one_thread_pool(workers: int, start: Literal["fork", "spawn"] = "fork") -> Pool:
    """A pool of `workers` processes, each on one torch thread, set before anything else runs
    there: a forked worker keeps its parent's thread count (and any cache holding it), and hangs
    in its first parallel op when the parent had used its thread pool (OpenMP is not fork-safe).
    fork: the workers inherit the imported modules; spawn: for CUDA, which a fork cannot keep."""
    context = multiprocessing.get_context(start)
    return context.Pool(workers, initializer=torch.set_num_threads, initargs=(1,))
