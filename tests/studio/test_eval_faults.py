"""Faults in eval: a failing trial is reported and the others go on; a stopped run resumes."""

from __future__ import annotations

import json

import torch

from energies.config import GuidanceConfig
from studio.cli import main
from studio.eval import runner
from studio.eval.runner import Trial, read_journal, run_trials, summarise
from studio.policies.checkpoint import load_policy


class NaNPolicy:
    """The bundled policy, but its velocity is NaN: what a broken VLA might return."""

    def __init__(self) -> None:
        self.inner = load_policy()
        self.spec = self.inner.spec

    def __getattr__(self, name: str):
        return getattr(self.inner, name)

    def velocity(self, actions, tau, context):
        return torch.full_like(actions, float("nan"))


def test_a_policy_returning_nan_fails_its_trial_only(tmp_path):
    runner._POLICIES["nan-policy", "cpu"] = NaNPolicy()
    config = GuidanceConfig().to_json()
    trials = [
        Trial("single_pick", "base", 0, config),
        Trial("single_pick", "base", 1, config, checkpoint="nan-policy"),
        Trial("single_pick", "base", 2, config),
    ]
    journal = tmp_path / "episodes.jsonl"
    episodes = run_trials(trials, workers=1, journal=journal)
    assert [e["seed"] for e in episodes] == [0, 1, 2]
    assert "error" not in episodes[0] and "error" not in episodes[2]
    assert "non-finite" in episodes[1]["error"]
    (row,) = summarise(episodes)
    assert row["trials"] == 2 and row["errors"] == 1 and row["success"]["count"] == 2
    assert [e["seed"] for e in read_journal(journal)] == [0, 1, 2]  # written as they finished


def test_a_stopped_run_resumes_without_rerunning_finished_trials(tmp_path, capsys):
    argv = ["eval", "--task", "single_pick", "--condition", "base", "--trials", "3", "--seed", "4"]
    argv += ["--workers", "1", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert json.loads((tmp_path / "results.json").read_text())["trials_per_minute"] > 0
    assert "trials per minute (1 workers)" in capsys.readouterr().out
    journal = tmp_path / "episodes.jsonl"
    lines = journal.read_text().splitlines()
    assert len(lines) == 3
    # A run stopped after its first episode, mid-way through writing the second line.
    first = json.loads(lines[0])
    first["wall_s"] = -1.0  # a mark: a re-run would not keep it
    journal.write_text(json.dumps(first) + "\n" + lines[1][: len(lines[1]) // 2])
    assert main(argv) == 1  # no silent overwrite of the stopped run
    assert main([*argv, "--resume"]) == 0
    results = json.loads((tmp_path / "results.json").read_text())
    assert [e["seed"] for e in results["episodes"]] == [4, 5, 6]
    assert results["episodes"][0]["wall_s"] == -1.0
    assert len(read_journal(journal)) == 3
