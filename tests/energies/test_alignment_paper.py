"""The paper's Algorithm 1 (alignment="paper"), checked against a line-by-line replay of it, with
the alignment's C loop and with its NumPy one (energies/terms/demo_path.py align)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest
import torch

from energies import DemoPathEnergy, advance_progress, fused_native, monotonic_alignment
from energies.terms.demo_path import align
from energies.trajectory import RobotTrajectory

F64 = torch.float64


def algorithm_1(points: list[list[float]], path: list[list[float]], k_curr: int = 0):
    """Algorithm 1 as the paper writes it, in plain Python: per waypoint, k* = argmin over
    k ≥ k_curr (first on ties), match, k_curr ← k*, stop once k_curr = N − 1."""
    pairs = []
    n = len(path)
    if k_curr >= n:
        return pairs
    for i, x in enumerate(points):
        best, best_d = None, math.inf
        for k in range(k_curr, n):
            d = math.dist(x, path[k])
            if d < best_d:
                best, best_d = k, d
        assert best is not None
        pairs.append((i, best))
        k_curr = best
        if k_curr == n - 1:
            break
    return pairs


@pytest.fixture(params=["c_loop", "numpy_loop"], autouse=True)
def loop(request, monkeypatch):
    """Every test here runs with the C loop and with the NumPy one."""
    if request.param == "numpy_loop":
        monkeypatch.setattr(fused_native, "_LIBRARY", None)
    elif not fused_native.available():
        if os.environ.get("OMNIGUIDE_NATIVE") == "0":
            pytest.skip("the C loops are switched off (OMNIGUIDE_NATIVE=0)")
        pytest.fail("the C loops are not built (no C compiler at install?)")
    return request.param


def chunk(points) -> torch.Tensor:
    return torch.tensor([points], dtype=F64)


def trajectory(x: torch.Tensor) -> RobotTrajectory:
    b, h = x.shape[:2]
    return RobotTrajectory(
        x,
        torch.eye(3, dtype=F64).expand(b, h, 3, 3),
        x[:, :, None],
        torch.zeros(1, dtype=F64),
        torch.zeros(b, h, dtype=F64),
    )


def pairs_of(index: torch.Tensor, matched: torch.Tensor) -> list[tuple[int, int]]:
    return [(i, int(index[0, i])) for i in range(index.shape[1]) if bool(matched[0, i])]


def test_a_slow_robot_waits_on_the_path():
    """Robot 1 cm a waypoint, person 2 cm a point: consecutive waypoints share a reference point
    (the strict form would pull waypoint i to h_i, twice as far ahead)."""
    path = [[0.02 * k, 0.0, 0.0] for k in range(8)]
    # x = 0.001, 0.011, 0.021, ...: nearest of k ≥ k_curr is h_0, h_1 (0.009 away), h_1 (0.001),
    # h_2 (0.009 vs h_1 0.011), h_2, h_3; 0.001 keeps every comparison free of ties.
    x = [[0.01 * i + 0.001, 0.0, 0.0] for i in range(6)]
    index, matched = monotonic_alignment(chunk(x), torch.tensor(path, dtype=F64))
    got = pairs_of(index, matched)
    assert got == algorithm_1(x, path)
    assert got == [(0, 0), (1, 1), (2, 1), (3, 2), (4, 2), (5, 3)]


def test_matching_stops_at_the_last_reference_point():
    """Once k_curr = N − 1 the later waypoints stay unmatched, with no pull on them."""
    path = [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]]
    x = [[0.0, 0.01, 0.0], [0.19, 0.0, 0.0], [0.5, 0.5, 0.5], [0.0, 0.0, 0.0]]
    index, matched = monotonic_alignment(chunk(x), torch.tensor(path, dtype=F64))
    assert pairs_of(index, matched) == algorithm_1(x, path) == [(0, 0), (1, 2)]
    sigma = 0.05
    value = DemoPathEnergy(torch.tensor(path, dtype=F64), sigma)(trajectory(chunk(x)))
    expected = (0.01**2 + 0.01**2) / (2 * sigma**2)
    assert float(value) == pytest.approx(expected, rel=1e-12)


def test_no_waypoint_matches_backwards():
    """After x_0 takes h_2, x_1 sitting on h_0 takes h_2 again (nearest of k ≥ 2), never h_0."""
    path = [[0.1 * k, 0.0, 0.0] for k in range(4)]
    x = [[0.2, 0.0, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]
    index, matched = monotonic_alignment(chunk(x), torch.tensor(path, dtype=F64))
    assert pairs_of(index, matched) == algorithm_1(x, path) == [(0, 2), (1, 2), (2, 2)]


@pytest.mark.parametrize("seed", range(20))
def test_random_chunks_match_the_replay(seed: int):
    """Random wiggly paths and chunks (several in one batch, a random start): the same pairs as
    the plain-Python replay, chunk by chunk."""
    g = torch.Generator().manual_seed(seed)
    m = int(torch.randint(1, 12, (1,), generator=g))
    path = torch.cumsum(torch.rand(m, 3, generator=g, dtype=F64) * 0.05, 0)
    x = torch.cumsum(torch.rand(3, 7, 3, generator=g, dtype=F64) * 0.04, 1)
    start = int(torch.randint(0, m, (1,), generator=g))
    index, matched = monotonic_alignment(x, path, start)
    for b in range(3):
        got = [(i, int(index[b, i])) for i in range(7) if bool(matched[b, i])]
        assert got == algorithm_1(x[b].tolist(), path.tolist(), start)


def test_progress_is_the_last_matched_point_and_the_next_chunk_may_match_it_again():
    path = torch.tensor([[0.1 * k, 0.0, 0.0] for k in range(6)], dtype=F64)
    executed = torch.tensor([[0.0, 0.0, 0.0], [0.12, 0.0, 0.0], [0.21, 0.0, 0.0]], dtype=F64)
    progress = advance_progress(path, executed, 0)
    assert progress == 2
    index, matched = monotonic_alignment(
        chunk([[0.19, 0.0, 0.0], [0.31, 0.0, 0.0]]), path, progress
    )
    assert pairs_of(index, matched) == [(0, 2), (1, 3)]
    # A path already finished (progress = N − 1) holds the hand at its end with one waypoint.
    index, matched = monotonic_alignment(chunk([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]), path, 5)
    assert pairs_of(index, matched) == [(0, 5)]


def test_unknown_alignment_is_refused():
    with pytest.raises(ValueError, match="alignment must be one of"):
        monotonic_alignment(chunk([[0.0, 0.0, 0.0]]), torch.zeros(2, 3, dtype=F64), 0, None, "x")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="alignment must be one of"):
        DemoPathEnergy(torch.zeros(2, 3, dtype=F64), alignment="loose")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="window must be None or >= 0"):
        monotonic_alignment(chunk([[0.0, 0.0, 0.0]]), torch.zeros(2, 3, dtype=F64), 0, -0.1)


@pytest.mark.parametrize("alignment", ["paper", "strict"])
def test_the_c_and_numpy_loops_agree_on_ties_windows_and_starts(alignment, loop, monkeypatch):
    """Points and paths on a whole-unit grid (exact ties everywhere: every squared distance is an
    integer), windows and starts past the end: the C loop and the NumPy one give the same index
    and mask, and with the paper's form and no window the plain replay's pairs."""
    if loop == "numpy_loop":
        pytest.skip("one run compares both loops")
    rng = np.random.default_rng(1)
    for trial in range(400):
        m, batch, horizon = rng.integers(1, 30), rng.integers(1, 6), rng.integers(1, 17)
        path = rng.integers(-4, 5, (m, 3)).astype(float)
        points = rng.integers(-4, 5, (batch, horizon, 3)).astype(float)
        start = int(rng.integers(0, m + 2))
        window = None if trial % 2 else float(rng.choice([0.5, 2.0, 10.0]))
        c = align(points, path, start, window, alignment)
        with monkeypatch.context() as patch:
            patch.setattr(fused_native, "_LIBRARY", None)
            numpy = align(points, path, start, window, alignment)
        np.testing.assert_array_equal(c[0], numpy[0])
        np.testing.assert_array_equal(c[1], numpy[1])
        if alignment == "paper" and window is None:
            for b in range(batch):
                got = [(i, int(c[0][b, i])) for i in range(horizon) if c[1][b, i]]
                assert got == algorithm_1(points[b].tolist(), path.tolist(), start)
