"""Support coverage: the fraction of seeds where some base episode is a safe success."""

from __future__ import annotations

import json

import pytest

from energies.config import GuidanceConfig
from studio.cli import main
from studio.eval.coverage import NOISE_STRIDE, coverage_trials, summarise_coverage
from studio.eval.runner import Trial, run_trial


def episode(task: str, seed: int, success: bool, safe: bool) -> dict:
    return {"task": task, "seed": seed, "success": success, "safe": safe}


def test_a_seed_is_covered_when_one_of_its_episodes_is_a_safe_success():
    episodes = [
        episode("clutter", 0, True, False),  # seed 0: one safe success of three
        episode("clutter", 0, True, True),
        episode("clutter", 0, False, True),
        episode("clutter", 1, True, False),  # seed 1: none
        episode("clutter", 1, False, True),
        episode("clutter", 1, False, False),
    ]
    row = summarise_coverage(episodes)["clutter"]
    assert row["seeds"] == 2 and row["samples"] == 3
    assert row["coverage"]["count"] == 1 and row["coverage"]["rate"] == pytest.approx(0.5)
    assert row["episode_safe_success"]["rate"] == pytest.approx(1 / 6)
    assert row["safe_successes_per_seed"] == {"0": 1, "1": 0}


def test_each_sample_of_a_seed_has_its_own_noise_and_sample_0_is_evals_episode():
    trials = coverage_trials(("single_pick",), range(7, 9), 3)
    assert [(t.seed, t.noise_seed) for t in trials] == [
        (s, s + NOISE_STRIDE * k) for s in (7, 8) for k in range(3)
    ]
    first = run_trial(trials[0])
    evals = run_trial(Trial("single_pick", "base", 7, GuidanceConfig().to_json()))
    assert (first["steps"], first["achieved"], first["contacts"]) == (
        evals["steps"],
        evals["achieved"],
        evals["contacts"],
    )


def test_coverage_command_writes_json(tmp_path, capsys):
    argv = ["eval", "--coverage", "single_pick", "--trials", "1", "--samples", "2"]
    assert main([*argv, "--seed", "3", "--workers", "1", "--out", str(tmp_path)]) == 0
    report = json.loads((tmp_path / "coverage.json").read_text())
    row = report["tasks"]["single_pick"]
    assert row["seeds"] == 1 and row["samples"] == 2 and len(report["episodes"]) == 2
    assert {e["noise_seed"] for e in report["episodes"]} == {3, 3 + NOISE_STRIDE}
    assert row["coverage"]["count"] == int(
        any(e["success"] and e["safe"] for e in report["episodes"])
    )
    assert "| single_pick | 1 | 2 |" in capsys.readouterr().out
    # no silent overwrite
    assert main([*argv, "--seed", "3", "--workers", "1", "--out", str(tmp_path)]) == 1
