"""A term kind defined here alone, registered for the test and unregistered after: a config names
it, the library builds and samples with it (on the generic path: it has no fused fast path), and
the gradient the sampler applies is the finite-difference gradient of its energy."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any, Literal

import pytest
import torch
from torch import Tensor

from energies import (
    AttractorEnergy,
    JointPositionDecoder,
    Panda,
    PolicySpec,
    SamplerSettings,
    sample,
)
from energies.config import ConfigError, build_field, build_guidance, from_json, term_kinds
from energies.fused import fuse
from energies.robot import READY_Q
from energies.terms import registry
from energies.terms.inputs import BuildInputs
from energies.trajectory import RobotTrajectory
from energies.validation import NonNegative, Number, Positive, Text, Vec3

F64 = torch.float64


@dataclass(frozen=True)
class PlanePullEnergy:
    """Σ over waypoints of (n·x − c)² / (2σ²): pulls the end effector onto the plane n·x = c."""

    normal: tuple[float, float, float]
    offset: float
    sigma: float

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        n = torch.as_tensor(self.normal, dtype=trajectory.ee_pos.dtype)
        height = trajectory.ee_pos @ n - self.offset
        return (height * height).sum(-1) / (2.0 * self.sigma**2)


@dataclass(frozen=True)
class PlanePullTerm:
    normal: Vec3
    offset: Number = 0.0
    name: Text = "plane_pull"
    weight: NonNegative = 1.0
    sigma: Positive = 0.1
    kind: Literal["plane_pull"] = "plane_pull"


def build_plane_pull(term: PlanePullTerm, inputs: BuildInputs) -> PlanePullEnergy:
    return PlanePullEnergy(term.normal, term.offset, term.sigma)


PLANE_PULL = registry.TermKind("plane_pull", PlanePullTerm, build_plane_pull, PlanePullEnergy)


@pytest.fixture
def plane_pull() -> Iterator[None]:
    registry.register(PLANE_PULL)
    try:
        yield
    finally:
        registry.unregister("plane_pull")


def document(*terms: dict[str, Any]) -> dict[str, Any]:
    return {"format": "omniguide.guidance", "version": 2, "terms": list(terms)}


PULL = {"kind": "plane_pull", "normal": [0.0, 0.0, 1.0], "offset": 0.3, "sigma": 0.05}
ATTRACT = {"kind": "attractor", "target": [0.5, 0.0, 0.3]}


class ZeroVelocityPolicy:
    """v = 0 over (B, H, 8) joint chunks: the clean estimate is the chunk, guidance moves it."""

    spec = PolicySpec(5, 8, "joint_position", 4)

    def prepare(self, observation: Any) -> Any:
        return observation

    def velocity(self, actions: Tensor, tau: Tensor, context: Any) -> Tensor:
        return torch.zeros_like(actions)


@pytest.fixture(scope="module")
def robot() -> Panda:
    return Panda(dtype=F64)


def test_a_config_names_a_registered_kind_and_reads_it_back_exactly(plane_pull):
    config = from_json(document(PULL, ATTRACT))
    assert config.terms[0] == PlanePullTerm((0.0, 0.0, 1.0), 0.3, sigma=0.05)
    assert from_json(config.to_json()) == config
    assert "plane_pull" in term_kinds()


def test_a_registered_kinds_bad_field_is_named_with_its_form(plane_pull):
    with pytest.raises(ConfigError, match=r"terms\[0\]\.sigma: must be a finite number > 0"):
        from_json(document({**PULL, "sigma": -1.0}))


def test_after_unregistering_a_config_naming_the_kind_is_refused(plane_pull):
    registry.unregister("plane_pull")
    try:
        with pytest.raises(ConfigError, match=r"terms\[0\]\.kind: must be one of"):
            from_json(document(PULL))
    finally:
        registry.register(PLANE_PULL)  # for the fixture to take away


def test_built_in_kinds_cannot_be_registered_twice_or_unregistered():
    with pytest.raises(ValueError, match="already registered"):
        registry.register(registry.kind("attractor"))
    with pytest.raises(ValueError, match="built in"):
        registry.unregister("attractor")


def test_unregistering_a_kind_that_shares_a_built_in_energy_keeps_that_energys_fast_path():
    def build(term: PlanePullTerm, inputs: BuildInputs) -> AttractorEnergy:
        return AttractorEnergy((0.0, 0.0, term.offset))

    registry.register(registry.TermKind("plane_pull", PlanePullTerm, build, AttractorEnergy))
    try:
        assert registry.acceleration(AttractorEnergy((0.5, 0.0, 0.3))) is not None
    finally:
        registry.unregister("plane_pull")
    assert registry.acceleration(AttractorEnergy((0.5, 0.0, 0.3))) is not None


def test_a_kind_without_a_fast_path_takes_the_generic_path(plane_pull, robot):
    decoder = JointPositionDecoder(robot)
    config = from_json(document(PULL, ATTRACT))
    field = build_field(config, None, F64)
    assert fuse(decoder, build_guidance(config, field), F64, "cpu") is None
    attract_only = from_json(document(ATTRACT))
    assert fuse(decoder, build_guidance(attract_only, field), F64, "cpu") is not None


def test_guided_sampling_lowers_the_new_terms_energy_along_its_finite_difference_gradient(
    plane_pull, robot
):
    decoder = JointPositionDecoder(robot)
    # a wide σ: the unclipped steps stay short enough to descend (the clip is off for the check)
    config = from_json(document({**PULL, "sigma": 0.5}))
    guidance = build_guidance(config, build_field(config, None, F64))
    g = torch.Generator().manual_seed(3)
    noise = 0.3 * torch.randn(2, 5, 8, generator=g, dtype=F64)
    noise[..., :7] += torch.tensor(READY_Q[:7], dtype=F64)  # around the ready pose
    settings = SamplerSettings(steps=4, init_selection=False, clip=1e6)
    result = sample(
        ZeroVelocityPolicy(), decoder, guidance, None, 2, settings, noise=noise, trace=True,
        dtype=F64,
    )  # fmt: skip

    def weighted(actions: Tensor) -> Tensor:
        return guidance(decoder(actions)).total.sum()

    # the first step's gradient, at the noise itself (v = 0), against central differences
    applied = result.trace[0].action_gradient
    h = 1e-6
    numeric = torch.zeros_like(noise)
    for index in [(0, 0, 1), (0, 4, 3), (1, 2, 0), (1, 3, 5), (1, 4, 7)]:
        step = torch.zeros_like(noise)
        step[index] = h
        numeric[index] = (weighted(noise + step) - weighted(noise - step)) / (2 * h)
        assert float(applied[index]) == pytest.approx(float(numeric[index]), rel=1e-5, abs=1e-8)
    assert float(applied.abs().max()) > 1e-3  # a gradient there to check, not zeros
    before = guidance(decoder(noise)).terms["plane_pull"]
    assert bool((result.term_energies["plane_pull"] < before).all())


def test_the_new_terms_gradient_passes_gradcheck_through_the_kinematics(plane_pull, robot):
    decoder = JointPositionDecoder(robot)
    config = from_json(document(PULL))
    guidance = build_guidance(config, build_field(config, None, F64))
    actions = 0.3 * torch.randn(2, 3, 8, generator=torch.Generator().manual_seed(1), dtype=F64)
    actions.requires_grad_(True)
    assert torch.autograd.gradcheck(lambda a: guidance(decoder(a)).total, (actions,))
