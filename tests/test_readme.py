"""The README's library example runs as written and does what it says."""

from __future__ import annotations

import re
from pathlib import Path

import torch

README = Path(__file__).resolve().parents[1] / "README.md"


def test_readme_example_runs_and_guidance_pulls_towards_the_target() -> None:
    text = README.read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) == 2
    namespace: dict = {}
    exec(compile(blocks[0], str(README), "exec"), namespace)
    result = namespace["result"]
    assert result.actions.shape == (8, 16, 8)
    assert torch.isfinite(result.actions).all()
    assert namespace["arrows"].shape == (8, 16, 3)
    # From the same noise, the unguided flow ends farther from the target than the guided one.
    decoder, policy = namespace["decoder"], namespace["policy"]
    from energies import sample

    plain = sample(policy, decoder, None, policy.prepare(None), 8, noise=result.noise)
    target = torch.tensor((0.5, 0.2, 0.3))
    guided_gap = (decoder(result.actions).ee_pos[:, -1] - target).norm(dim=-1)
    plain_gap = (decoder(plain.actions).ee_pos[:, -1] - target).norm(dim=-1)
    assert guided_gap.mean() < plain_gap.mean() - 0.05, (guided_gap, plain_gap)


def test_readme_pi0_example_runs_and_steers_towards_the_target() -> None:
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    namespace: dict = {}
    exec(compile(blocks[1], str(README), "exec"), namespace)
    steered, decoder, pi0 = namespace["steered"], namespace["decoder"], namespace["pi0"]
    assert steered.actions.shape == (4, 15, 8) and torch.isfinite(steered.actions).all()
    from energies import sample

    context = pi0.prepare(namespace["state"])
    plain = sample(pi0, decoder, None, context, 4, noise=steered.noise)
    target = torch.tensor((0.5, 0.2, 0.3))
    guided_gap = (decoder(steered.actions).ee_pos - target).norm(dim=-1).mean()
    plain_gap = (decoder(plain.actions).ee_pos - target).norm(dim=-1).mean()
    assert guided_gap < plain_gap - 0.04, (guided_gap, plain_gap)  # measured 0.26 vs 0.34 m


def test_readme_is_a_short_manual() -> None:
    # Details live in docs/; the README stays a page a new user reads through.
    lines = README.read_text().splitlines()
    assert len(lines) <= 300, f"README.md has {len(lines)} lines; move details to docs/"
