"""The fused guidance step (energies/fused.py) against the autograd reference: the same energies
and gradients to 1e-6 in float64, over random configurations and clouds, for every term kind and
field it covers and at every clip setting; and the settings it does not cover fall back."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import torch
from torch import Tensor

import energies.field
from energies import (
    ApproachOrientationEnergy,
    AttractorEnergy,
    CollisionEnergy,
    DemoPathEnergy,
    Guidance,
    JointPositionDecoder,
    Panda,
    PolicySpec,
    RelativeEEDecoder,
    SamplerSettings,
    SphereRepeller,
    Term,
    UnionField,
    Unnormalizer,
    VoxelDistanceField,
    sample,
)
from energies.fused import fuse
from energies.robot import READY_Q
from energies.sampler import CLIP_PLACEMENTS, CLIP_SCOPES
from energies.terms import PlaneField, per_sphere
from energies.terms.collision import GroupBarrier

F64 = torch.float64
LOWER, UPPER = (-0.1, -0.6, -0.05), (1.0, 0.6, 0.9)


def close(actual: Tensor, expected: Tensor) -> None:
    torch.testing.assert_close(actual, expected, atol=1e-6, rtol=1e-6)


@pytest.fixture(scope="module")
def robot() -> Panda:
    return Panda(dtype=F64)


def random_cloud(seed: int) -> Tensor:
    """A table slab and three random boxes' surfaces in front of the robot."""
    g = torch.Generator().manual_seed(seed)
    parts = [
        torch.rand(4000, 3, generator=g, dtype=F64) * torch.tensor([1.0, 1.2, 0.02])
        + torch.tensor([0.0, -0.6, -0.02])
    ]
    for _ in range(3):
        centre = torch.tensor([0.3, -0.4, 0.0]) + torch.rand(3, generator=g) * torch.tensor(
            [0.5, 0.8, 0.5]
        )
        half = 0.03 + 0.1 * torch.rand(3, generator=g)
        u = torch.rand(1500, 3, generator=g) * 2 - 1
        axis = torch.randint(0, 3, (1500,), generator=g)
        u[torch.arange(1500), axis] = torch.sign(u[torch.arange(1500), axis])
        parts.append((centre + u * half).to(F64))
    return torch.cat(parts)


def voxel_field(seed: int, voxel: float = 0.03) -> VoxelDistanceField:
    return VoxelDistanceField.from_points(random_cloud(seed), LOWER, UPPER, voxel, dtype=F64)


def random_actions(seed: int, batch: int = 4, horizon: int = 6, spread: float = 1.0) -> Tensor:
    """Normalised chunks around the ready pose (see decoder()); finger values cross both ends of
    the travel, some configurations reach out of the field's box."""
    g = torch.Generator().manual_seed(seed)
    return spread * torch.randn(batch, horizon, 8, generator=g, dtype=F64)


def decoder(robot: Panda, mode: str = "mean_std") -> JointPositionDecoder:
    if mode == "none":
        return JointPositionDecoder(robot)
    if mode == "mean_std":
        return JointPositionDecoder(
            robot, Unnormalizer("mean_std", [*READY_Q, 0.02], [0.4] * 7 + [0.03])
        )
    low = [q - 0.6 for q in READY_Q] + [-0.01]
    high = [q + 0.6 for q in READY_Q] + [0.05]
    return JointPositionDecoder(robot, Unnormalizer("min_max", low, high))


def term_kinds(robot: Panda, seed: int) -> dict[str, Guidance]:
    field = voxel_field(seed)
    barriers, weights = per_sphere(
        robot.sphere_links, {"hand": GroupBarrier(0.08, 2.0), "arm": GroupBarrier(0.2, 0.5)}, 0.12
    )
    target = (0.5, 0.1, 0.25)
    # A wrist path through the chunks' reach (the ready pose's hand is near its start).
    along = torch.linspace(0.0, 1.0, 40, dtype=F64)
    path = torch.stack([0.3 + 0.35 * along, -0.2 + 0.4 * along, 0.55 - 0.3 * along**2], -1)
    demo = DemoPathEnergy(path, 0.05)
    return {
        "collision": Guidance([Term("collision", 0.03, CollisionEnergy(field, barrier=0.15))]),
        "collision_groups": Guidance(
            [Term("collision", 0.03, CollisionEnergy(field, barriers, weights=weights))]
        ),
        "union_with_repellers": Guidance(
            [
                Term(
                    "collision",
                    0.03,
                    CollisionEnergy(
                        UnionField(
                            (
                                field,
                                SphereRepeller((0.45, 0.0, 0.4), 0.08),
                                SphereRepeller((0.3, 0.2, 0.6), 0.05),
                            )
                        ),
                        barrier=0.15,
                    ),
                )
            ]
        ),
        "repellers_only": Guidance(
            [
                Term(
                    "collision",
                    0.03,
                    CollisionEnergy(UnionField((SphereRepeller((0.45, 0.0, 0.4), 0.1),)), 0.2),
                )
            ]
        ),
        "empty_union": Guidance([Term("collision", 0.03, CollisionEnergy(UnionField(()), 0.2))]),
        "support": Guidance([Term("support", 0.1, CollisionEnergy(PlaneField(0.0), 0.05))]),
        "attractor_all": Guidance([Term("attractor", 5.0, AttractorEnergy(target, 0.1))]),
        "attractor_last": Guidance([Term("attractor", 5.0, AttractorEnergy(target, 0.1, "last"))]),
        "attractor_first_k": Guidance([Term("attractor", 5.0, AttractorEnergy(target, 0.1, 3))]),
        "orientation": Guidance([Term("orientation", 0.7, ApproachOrientationEnergy(target))]),
        "orientation_first_k": Guidance(
            [Term("orientation", 0.7, ApproachOrientationEnergy(target, waypoints=2))]
        ),
        "demo_path": Guidance([Term("demo", 0.3, demo)]),
        "demo_path_strict_window": Guidance(
            [
                Term(
                    "demo",
                    0.3,
                    DemoPathEnergy(path, 0.08, progress=6, window=0.1, alignment="strict"),
                )
            ]
        ),
        "demo_with_collision": Guidance(
            [
                Term("collision", 0.03, CollisionEnergy(field, barrier=0.15)),
                Term("demo", 0.3, demo),
            ]
        ),
        "all_together": Guidance(
            [
                Term("collision", 0.03, CollisionEnergy(field, barriers, weights=weights)),
                Term("support", 0.1, CollisionEnergy(PlaneField(0.0), 0.05)),
                Term("attractor", 5.0, AttractorEnergy(target, 0.1, 4)),
                Term("orientation", 0.7, ApproachOrientationEnergy(target)),
                Term("muted", 0.0, AttractorEnergy((0.2, 0.2, 0.2), 0.1)),
            ]
        ),
    }


def reference(decode: Any, guidance: Guidance, actions: Tensor) -> tuple[Any, Tensor, dict]:
    leaf = actions.clone().requires_grad_(True)
    value = guidance(decode(leaf))
    total = (
        torch.autograd.grad(value.total.sum(), leaf, retain_graph=True, allow_unused=True)[0]
        if value.total.requires_grad
        else None
    )
    own = {}
    for t in guidance.terms:
        e = value.terms[t.name]
        g = (
            torch.autograd.grad(e.sum(), leaf, retain_graph=True, allow_unused=True)[0]
            if e.requires_grad
            else None
        )
        own[t.name] = torch.zeros_like(actions) if g is None else g
    return value, torch.zeros_like(actions) if total is None else total, own


KINDS = [
    "collision",
    "collision_groups",
    "union_with_repellers",
    "repellers_only",
    "empty_union",
    "support",
    "attractor_all",
    "attractor_last",
    "attractor_first_k",
    "orientation",
    "orientation_first_k",
    "demo_path",
    "demo_path_strict_window",
    "demo_with_collision",
    "all_together",
]


@pytest.mark.parametrize("kind", KINDS)
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("lookup", ["grid_sample", "corner_table"])
def test_fused_energies_and_gradients_equal_autograd_for_each_term_kind(
    robot, kind, seed, lookup, monkeypatch
):
    # a fresh field interpolates with grid_sample; after CORNER_TABLE_AFTER queries, by its table
    monkeypatch.setattr(
        energies.field, "CORNER_TABLE_AFTER", 0 if lookup == "corner_table" else 10**9
    )
    decode = decoder(robot, ("mean_std", "min_max", "none")[seed])
    guidance = term_kinds(robot, seed)[kind]
    actions = random_actions(seed, spread=0.3 if seed == 2 else 1.0)
    fast = fuse(decode, guidance, F64, "cpu")
    assert fast is not None
    value, total, own = reference(decode, guidance, actions)
    weights = {t.name: t.weight for t in guidance.terms}
    fused, gradient = fast.gradient(actions, weights)
    close(fused.value.total, value.total.detach())
    for name, energy in value.terms.items():
        close(fused.value.terms[name], energy.detach())
    close(gradient, total)
    names = [t.name for t in guidance.terms]
    _, per_term = fast.term_gradients(actions, names)
    for name, g in zip(names, per_term, strict=True):
        close(g, own[name])
    forward_only = fast.value(actions)
    close(forward_only.total, value.total.detach())


def test_the_collision_test_really_reaches_obstacles(robot):
    """The clouds and configurations above put spheres inside the barrier, so the equalities test
    the barrier's gradient, not zeros."""
    guidance = term_kinds(robot, 0)["collision"]
    value, total, _ = reference(decoder(robot), guidance, random_actions(0))
    assert bool((value.terms["collision"] > 1.0).all())
    assert float(total.abs().max()) > 0.1


def test_a_grid_too_large_for_a_corner_table_keeps_grid_sample_and_the_same_numbers(
    robot, monkeypatch
):
    monkeypatch.setattr(energies.field, "CORNER_TABLE_BYTES", 1000)  # as for a fine grid
    monkeypatch.setattr(energies.field, "CORNER_TABLE_AFTER", 0)
    guidance = term_kinds(robot, 1)["collision"]
    field = guidance.terms[0].energy.field
    fast = fuse(decoder(robot), guidance, F64, "cpu")
    assert fast is not None
    actions = random_actions(1)
    _, total, _ = reference(decoder(robot), guidance, actions)
    close(fast.gradient(actions, {"collision": 0.03})[1], total)
    assert field.cell_corners() is None


def test_cell_minimum_bounds_the_field_from_below_inside_and_outside_its_box():
    field = voxel_field(3, voxel=0.04)
    g = torch.Generator().manual_seed(3)
    points = torch.rand(20000, 3, generator=g, dtype=F64) * 1.6 - 0.3  # some beyond the box
    bound = field.bounded(points.T.contiguous()).bound
    value = field(points)
    assert bool((bound <= value + 1e-12).all())
    assert float((value - bound).max()) < 3 * 0.04  # tight to a few voxels


def test_cell_minimum_is_the_least_of_each_cells_eight_corners():
    field = voxel_field(3, voxel=0.04)
    grid = field.distance_grid.numpy()
    x, y, z = grid.shape
    corners = [
        grid[a : x - 1 + a, b : y - 1 + b, c : z - 1 + c]
        for a in (0, 1)
        for b in (0, 1)
        for c in (0, 1)
    ]
    expected = np.min(np.stack(corners), axis=0).reshape(-1)
    np.testing.assert_array_equal(field.cell_minimum().numpy(), expected)
    values = field.distance_grid[None, None]
    pooled = -torch.nn.functional.max_pool3d(-values, kernel_size=2, stride=1)
    assert torch.equal(field.cell_minimum(), pooled.reshape(-1))


class TinyPolicy:
    """A smooth float64 velocity over (B, H, 8) chunks, differentiable (for jacobian="policy")."""

    def __init__(self, horizon: int = 6, steps: int = 4) -> None:
        g = torch.Generator().manual_seed(7)
        self.weight = 0.3 * torch.randn(8, 8, generator=g, dtype=F64)
        self.spec = PolicySpec(horizon, 8, "joint_position", steps)

    def prepare(self, observation: Any) -> Any:
        return observation

    def velocity(self, actions: Tensor, tau: Tensor, context: Any) -> Tensor:
        return torch.tanh(actions @ self.weight + tau[:, None, None]) - 0.5 * actions


@pytest.mark.parametrize("scope", CLIP_SCOPES)
@pytest.mark.parametrize("placement", CLIP_PLACEMENTS)
@pytest.mark.parametrize("jacobian", ["identity", "policy"])
@pytest.mark.parametrize("clip", [0.5, 1e6])
def test_sampling_with_the_fused_step_equals_the_autograd_step(
    robot, scope, placement, jacobian, clip
):
    policy = TinyPolicy()
    guidance = term_kinds(robot, 1)["all_together"]
    decode = decoder(robot)
    settings = SamplerSettings(
        steps=4,
        init_candidates=3,
        init_steps=1,
        clip=clip,
        clip_scope=scope,
        clip_placement=placement,
        jacobian=jacobian,
    )
    noise = random_actions(5, batch=3 * 3).reshape(3, 3, 6, 8)
    results = [
        sample(policy, decode, guidance, None, 3, settings, noise=noise, trace=True, fused=f)
        for f in (True, False)
    ]
    fused, eager = results
    close(fused.actions, eager.actions)
    close(fused.energy, eager.energy)
    assert fused.init_energies is not None and eager.init_energies is not None
    close(fused.init_energies, eager.init_energies)
    for a, b in zip(fused.trace, eager.trace, strict=True):
        close(a.action_gradient, b.action_gradient)
        close(a.trajectory.sphere_centres, b.trajectory.sphere_centres)
        for name in b.term_energies:
            close(a.term_energies[name], b.term_energies[name])
            close(a.gradients[name].ee_pos, b.gradients[name].ee_pos)
            close(a.gradients[name].sphere_centres, b.gradients[name].sphere_centres)
    if clip == 0.5:  # the clip binds, so the clip settings were really exercised
        norms = [float(s.action_gradient.flatten(1).norm(dim=-1).max()) for s in eager.trace]
        assert max(norms) > 0.1


def test_settings_the_fused_step_does_not_cover_fall_back_to_autograd(robot):
    field = voxel_field(0)
    exact = VoxelDistanceField.from_points(random_cloud(0), LOWER, UPPER, 0.03, "exact", F64)
    covered = Guidance([Term("collision", 0.03, CollisionEnergy(field, 0.15))])
    decode = decoder(robot)
    assert fuse(decode, covered, F64, "cpu") is not None
    assert fuse(decode, None, F64, "cpu") is None
    exact_guidance = Guidance([Term("collision", 0.03, CollisionEnergy(exact, 0.15))])
    assert fuse(decode, exact_guidance, F64, "cpu") is None
    assert fuse(decode, covered, torch.float32, "cpu") is None  # robot and field are float64
    relative = RelativeEEDecoder(torch.zeros(3, dtype=F64), torch.eye(3, dtype=F64))
    assert fuse(relative, covered, F64, "cpu") is None

    # sample() with an uncovered term still runs (autograd) and equals fused=False exactly.
    mixed = Guidance([*covered.terms, Term("exact", 0.02, CollisionEnergy(exact, 0.15))])
    policy = TinyPolicy()
    settings = SamplerSettings(steps=3, init_candidates=2, init_steps=1)
    noise = random_actions(9, batch=4).reshape(2, 2, 6, 8)
    a = sample(policy, decode, mixed, None, 2, settings, noise=noise, fused=True)
    b = sample(policy, decode, mixed, None, 2, settings, noise=noise, fused=False)
    assert torch.equal(a.actions, b.actions)


def test_float32_fused_sampling_matches_the_reference_to_rounding():
    """The default dtype: the bench's accuracy check at full size, here at a small one."""
    robot = Panda()
    field = VoxelDistanceField.from_points(random_cloud(4).float(), LOWER, UPPER, 0.03)
    guidance = Guidance(
        [
            Term("collision", 0.02, CollisionEnergy(field, barrier=0.15)),
            Term("attractor", 5.0, AttractorEnergy((0.55, 0.1, 0.2), sigma=0.1)),
        ]
    )
    decode = JointPositionDecoder(
        robot, Unnormalizer("mean_std", [*READY_Q, 0.02], [0.3] * 7 + [0.01])
    )
    policy = TinyPolicy()
    policy.weight = policy.weight.float()
    noise = random_actions(2, batch=6).float().reshape(2, 3, 6, 8)
    settings = SamplerSettings(steps=4, init_candidates=3, init_steps=1)
    a = sample(policy, decode, guidance, None, 2, settings, noise=noise, fused=True)
    b = sample(policy, decode, guidance, None, 2, settings, noise=noise, fused=False)
    torch.testing.assert_close(a.actions, b.actions, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("scope", ["waypoint", "entry"])
def test_the_step_clipped_in_numpy_gives_one_chunk_with_or_without_a_trace(
    robot, scope, monkeypatch
):
    """On the CPU the per-term clip of the waypoint and entry scopes runs on the NumPy arrays, and
    a step without a trace skips the value: the same chunk either way, the autograd one to 1e-6."""
    import energies.sampler

    calls = []
    numpy_clip = energies.sampler._clipped_host
    monkeypatch.setattr(
        energies.sampler, "_clipped_host", lambda *a: calls.append(1) or numpy_clip(*a)
    )
    policy = TinyPolicy()
    guidance = term_kinds(robot, 1)["all_together"]
    decode = decoder(robot)
    settings = SamplerSettings(
        steps=4, init_candidates=3, init_steps=1, clip=0.5, clip_scope=scope, clip_placement="term"
    )
    noise = random_actions(5, batch=9).reshape(3, 3, 6, 8)
    plain, traced, eager = (
        sample(policy, decode, guidance, None, 3, settings, noise=noise, trace=t, fused=f)
        for t, f in ((False, True), (True, True), (False, False))
    )
    assert len(calls) == 2 * settings.steps  # the fused runs; the autograd one clips in torch
    assert torch.equal(plain.actions, traced.actions)
    close(plain.actions, eager.actions)
    close(plain.energy, eager.energy)
