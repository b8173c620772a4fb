"""python -m studio.bench.gpu_check: a clear refusal without CUDA, and its figures (here on the
CPU with a tiny stand-in for the 300M expert) for both policies."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from studio.bench import gpu_check


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has a CUDA device")
def test_without_cuda_it_says_so_and_measures_nothing(capsys):
    assert gpu_check.main([]) == 2
    err = capsys.readouterr().err
    assert "no CUDA device" in err and "nothing was measured" in err


@pytest.mark.usefixtures("one_torch_thread")
def test_it_prints_guided_against_unguided_for_both_policies(capsys, tmp_path: Path):
    out = tmp_path / "gpu.json"
    args = ["--device", "cpu", "--repeats", "1", "--expert-width", "32", "--expert-layers", "1"]
    assert gpu_check.main([*args, "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    report = json.loads(out.read_text())
    for name in ("bundled", "expert"):
        assert f"{name} policy" in printed
        result = report["policies"][name]
        assert set(result["median_ms"]) >= {"unguided_chunk", "guided_chunk_identity"}
        assert result["over_unguided"]["guided_chunk_identity"] > 1.0


def test_the_expert_is_of_pi0_action_expert_size():
    with torch.device("meta"):  # no memory for 300M weights
        policy = gpu_check.expert_policy(**gpu_check.EXPERT)
    parameters = sum(p.numel() for p in policy.network.parameters())
    assert 2.5e8 < parameters < 3.5e8
