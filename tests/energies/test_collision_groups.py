"""Per-group barriers (fingers, hand, wrist, arm), the support plane, the attractor on the first
k waypoints: analytic values and finite differences."""

from __future__ import annotations

import math

import pytest
import torch

from energies import AttractorEnergy, CollisionEnergy, Panda, RobotTrajectory, SphereRepeller
from energies.terms import GROUP_NAMES, SPHERE_GROUPS, GroupBarrier, PlaneField, per_sphere

F64 = torch.float64


def spheres_trajectory(centres: torch.Tensor, radii: torch.Tensor) -> RobotTrajectory:
    b, h = centres.shape[:2]
    return RobotTrajectory(
        centres[:, :, 0],
        torch.eye(3, dtype=F64).expand(b, h, 3, 3),
        centres,
        radii,
        torch.zeros(b, h, dtype=F64),
    )


def test_every_panda_sphere_is_in_exactly_one_group():
    links = Panda().sphere_links
    barriers, weights = per_sphere(links, {}, 0.15)
    assert barriers.shape == weights.shape == (61,)
    assert torch.all(barriers == 0.15) and torch.all(weights == 1.0)
    counted = sum(sum(link in members for link in links) for members in SPHERE_GROUPS.values())
    assert counted == 61
    assert set(GROUP_NAMES) == {"fingers", "hand", "wrist", "arm"}


def test_groups_set_their_own_barrier_and_weight():
    links = ("panda_leftfinger", "panda_hand", "panda_link7", "panda_link3")
    groups = {"fingers": GroupBarrier(0.02, 0.5), "wrist": GroupBarrier(0.1, 0.01)}
    barriers, weights = per_sphere(links, groups, 0.15)
    assert barriers.tolist() == [0.02, 0.15, 0.1, 0.15]
    assert weights.tolist() == [0.5, 1.0, 0.01, 1.0]
    with pytest.raises(ValueError, match="sphere groups must be among"):
        per_sphere(links, {"toes": GroupBarrier(0.1)}, 0.15)


def test_per_sphere_barrier_matches_the_formula_and_finite_differences():
    """Three spheres at known clearances from a repeller, each with its own d and w:
    E = Σ w_s (−log(s/d_s)) where s < d_s, and its gradient matches central differences."""
    field = SphereRepeller((0.0, 0.0, 0.0), 0.1)
    radii = torch.tensor([0.01, 0.02, 0.03], dtype=F64)
    clearances = torch.tensor([0.015, 0.05, 0.2], dtype=F64)
    directions = torch.tensor([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.6, 0.8]], dtype=F64)
    centres = (directions * (0.1 + radii + clearances)[:, None])[None, None]
    barriers = torch.tensor([0.02, 0.1, 0.15], dtype=F64)
    weights = torch.tensor([0.5, 2.0, 3.0], dtype=F64)
    energy = CollisionEnergy(field, barrier=barriers, weights=weights)
    value = float(energy(spheres_trajectory(centres, radii)))
    expected = 0.5 * -math.log(0.015 / 0.02) + 2.0 * -math.log(0.05 / 0.1)  # third: beyond d
    assert value == pytest.approx(expected, rel=1e-6)
    leaf = centres.clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(energy(spheres_trajectory(leaf, radii)).sum(), leaf)
    eps = 1e-6
    for s in range(3):
        for axis in range(3):
            plus, minus = centres.clone(), centres.clone()
            plus[0, 0, s, axis] += eps
            minus[0, 0, s, axis] -= eps
            fd = (
                float(energy(spheres_trajectory(plus, radii)))
                - float(energy(spheres_trajectory(minus, radii)))
            ) / (2 * eps)
            assert float(grad[0, 0, s, axis]) == pytest.approx(fd, abs=1e-5)
    assert torch.all(grad[0, 0, 2] == 0)  # beyond its barrier: no push


def test_support_plane_pushes_up_only_within_its_barrier():
    plane = PlaneField(height=0.0)
    radii = torch.tensor([0.01, 0.01], dtype=F64)
    centres = torch.tensor([[[[0.3, 0.0, 0.02], [0.3, 0.1, 0.2]]]], dtype=F64, requires_grad=True)
    energy = CollisionEnergy(plane, barrier=0.03)
    value = energy(spheres_trajectory(centres, radii))
    assert float(value.detach()) == pytest.approx(-math.log(0.01 / 0.03), rel=1e-9)
    (grad,) = torch.autograd.grad(value.sum(), centres)
    # d/dz of −log((z − r)/d) = −1/(z − r): downhill is up.
    torch.testing.assert_close(grad[0, 0, 0], torch.tensor([0.0, 0.0, -1 / 0.01], dtype=F64))
    assert torch.all(grad[0, 0, 1] == 0)
    below = torch.tensor([[[[0.3, 0.0, -0.05]]]], dtype=F64)
    assert math.isfinite(float(energy(spheres_trajectory(below, radii[:1]))))


def test_attractor_on_the_first_k_waypoints():
    x = torch.tensor([[[0.1 * i, 0.0, 0.0] for i in range(5)]], dtype=F64, requires_grad=True)
    traj = spheres_trajectory(x[:, :, None], torch.zeros(1, dtype=F64))
    sigma = 0.2
    energy = AttractorEnergy((0.0, 0.0, 0.0), sigma=sigma, waypoints=2)
    value = energy(traj)
    assert float(value.detach()) == pytest.approx((0.0 + 0.01) / (2 * sigma**2), rel=1e-12)
    (grad,) = torch.autograd.grad(value.sum(), x)
    assert torch.all(grad[0, 2:] == 0)
    torch.testing.assert_close(grad[0, 1], torch.tensor([0.1 / sigma**2, 0.0, 0.0], dtype=F64))
    longer = AttractorEnergy((0.0, 0.0, 0.0), sigma=sigma, waypoints=99)(traj)  # k > H: all
    whole = AttractorEnergy((0, 0, 0), sigma)(traj)
    assert float(longer.detach()) == pytest.approx(float(whole.detach()))
