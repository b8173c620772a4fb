"""`SamplerSettings.score_only`: terms of those kinds score the initial noise but do not bend the
denoising, on the fused and the autograd step alike; a config names the kinds and a bad one is
refused with its field."""

from __future__ import annotations

import json
from dataclasses import replace

import pytest
import torch
from flow_fixtures import F64, MODE, PointDecoder, attractor_guidance, seeded, two_mode_policy
from test_fused import TinyPolicy, decoder, random_actions, term_kinds

from energies import Guidance, Panda, SamplerSettings, sample
from energies.config import ConfigError, GuidanceConfig, from_json
from energies.sampler import steering
from energies.terms.attractor import AttractorTerm

ALL = "all_together"  # collision, support, attractor, orientation and a muted attractor


@pytest.fixture(scope="module")
def robot() -> Panda:
    return Panda()


def without_attractors(guidance: Guidance) -> Guidance:
    return Guidance([t for t in guidance.terms if t.name not in ("attractor", "muted")])


@pytest.mark.parametrize("fused", [True, False])
def test_a_score_only_attractor_leaves_the_denoising_to_the_other_terms(robot, fused) -> None:
    """Selection off: the chunk denoised under the whole guidance with the attractors score-only
    is the chunk of the guidance without them, to rounding, and not the whole guidance's."""
    policy, decode = TinyPolicy(), decoder(robot)
    guidance = term_kinds(robot, 1)[ALL]
    noise = random_actions(3, batch=4)
    off = SamplerSettings(steps=4, init_selection=False, clip_placement="term")
    quiet = replace(off, score_only=("attractor",))
    run = lambda g, s: sample(policy, decode, g, None, 4, s, noise=noise, fused=fused).actions  # noqa: E731
    scored = run(guidance, quiet)
    torch.testing.assert_close(scored, run(without_attractors(guidance), off), atol=1e-9, rtol=0)
    assert (scored - run(guidance, off)).abs().max() > 1e-4  # the attractor does steer when on


def test_the_selection_still_reads_a_score_only_term() -> None:
    """A two-mode prior and an attractor at one mode, score-only, selection on: the noise chosen
    is the one the selection alone chooses, and the chunk is its plain denoising (to rounding:
    a guided step of zero gradient adds δ·v where the plain one adds v / steps)."""
    policy = two_mode_policy()
    guidance = attractor_guidance(MODE, weight=1.0, sigma=0.5)
    settings = SamplerSettings(steps=20, init_candidates=8, score_only=("attractor",))
    result = sample(
        policy, PointDecoder(), guidance, None, 200, settings, generator=seeded(0), dtype=F64
    )
    alone = replace(settings, score_only=(), denoise_guidance=False)
    selected = sample(
        policy, PointDecoder(), guidance, None, 200, alone, generator=seeded(0), dtype=F64
    )
    torch.testing.assert_close(result.noise, selected.noise, atol=0, rtol=0)
    torch.testing.assert_close(result.actions, selected.actions, atol=1e-12, rtol=0)
    assert (result.actions[:, 0, 0] > 0).double().mean() >= 0.95  # the attracted mode


def test_steering_zeroes_only_the_named_kinds(robot) -> None:
    guidance = term_kinds(robot, 1)[ALL]
    steer = steering(guidance, ("attractor", "orientation"))
    weights = {t.name: t.weight for t in steer.terms}
    assert weights == {
        "collision": 0.03,
        "support": 0.1,
        "attractor": 0.0,
        "orientation": 0.0,
        "muted": 0.0,
    }
    assert steering(guidance, ()) is guidance


def test_a_config_names_score_only_kinds_and_refuses_another_word() -> None:
    document = GuidanceConfig(terms=(AttractorTerm(target=(0.5, 0.0, 0.3)),)).to_json()
    document["sampler"]["score_only"] = ["attractor"]
    assert from_json(json.loads(json.dumps(document)), "mine.json").sampler.score_only == (
        "attractor",
    )
    document["sampler"]["score_only"] = ["atractor"]
    with pytest.raises(
        ConfigError, match=r"mine.json: sampler.score_only\[0\]: must be a term kind"
    ):
        from_json(document, "mine.json")
    document["sampler"]["score_only"] = "attractor"
    with pytest.raises(ConfigError, match="mine.json: sampler.score_only: must be a list"):
        from_json(document, "mine.json")
