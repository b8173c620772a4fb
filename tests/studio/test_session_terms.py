"""The studio's session keeps a config's terms of kinds it has no sliders for: the support plane
and a kind registered in energies.terms.registry (one registered here, taken away after)."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Literal

import pytest

from energies.config import AttractorTerm, GuidanceConfig, SupportTerm
from energies.terms import registry
from energies.terms.attractor import AttractorEnergy
from energies.terms.inputs import BuildInputs
from energies.validation import NonNegative, Text, Vec3
from studio.app.state import Session, load_session, save_session


@dataclass(frozen=True)
class StayNearTerm:
    target: Vec3
    name: Text = "stay_near"
    weight: NonNegative = 1.0
    kind: Literal["stay_near"] = "stay_near"


def build_stay_near(term: StayNearTerm, inputs: BuildInputs) -> AttractorEnergy:
    return AttractorEnergy(term.target, 0.2)


@pytest.fixture
def stay_near() -> Iterator[None]:
    registry.register(
        registry.TermKind("stay_near", StayNearTerm, build_stay_near, AttractorEnergy, ("target",))
    )
    try:
        yield
    finally:
        registry.unregister("stay_near")


def test_terms_of_kinds_without_sliders_survive_an_import_a_save_and_a_load(stay_near, tmp_path):
    kept = (SupportTerm(height=0.4), StayNearTerm((0.5, 0.1, 0.3), weight=0.7))
    config = GuidanceConfig(terms=(*kept, AttractorTerm((0.5, 0.0, 0.3), name="cube")))
    session = Session().with_config(config)
    assert session.other_terms == kept
    assert set(kept) <= set(session.guidance_config().terms)
    save_session(session, tmp_path / "session.json")
    assert load_session(tmp_path / "session.json").guidance_config() == session.guidance_config()


def test_a_fresh_session_keeps_evals_support_plane_and_nothing_else():
    assert [t.kind for t in Session().other_terms] == ["support"]
