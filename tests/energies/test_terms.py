"""Energy terms and their composition: gradchecks, analytic cases, Algorithm 1 by hand, descent.

Every trajectory here is built directly (no policy, no kinematics), in float64.
"""

from __future__ import annotations

import math

import pytest
import torch

from energies.field import NO_OBSTACLE_DISTANCE, SphereRepeller, UnionField
from energies.guidance import Guidance, Term
from energies.terms import (
    ApproachOrientationEnergy,
    AttractorEnergy,
    CollisionEnergy,
    DemoPathEnergy,
    advance_progress,
    monotonic_alignment,
)
from energies.trajectory import RobotTrajectory

F64 = torch.float64


# ----------------------------------------------------------------------------- helpers


def make_trajectory(
    ee_pos: torch.Tensor,
    ee_rot: torch.Tensor | None = None,
    sphere_centres: torch.Tensor | None = None,
    sphere_radii: torch.Tensor | None = None,
) -> RobotTrajectory:
    """A RobotTrajectory around ee_pos (B, H, 3); identity rotations and one zero-radius sphere
    at the end effector unless given."""
    batch, horizon = ee_pos.shape[:2]
    if ee_rot is None:
        ee_rot = torch.eye(3, dtype=ee_pos.dtype).expand(batch, horizon, 3, 3).clone()
    if sphere_centres is None:
        sphere_centres = ee_pos.detach()[:, :, None, :].clone()
    if sphere_radii is None:
        sphere_radii = torch.zeros(sphere_centres.shape[2], dtype=ee_pos.dtype)
    gripper = torch.zeros(batch, horizon, dtype=ee_pos.dtype)
    return RobotTrajectory(ee_pos, ee_rot, sphere_centres, sphere_radii, gripper)


def frame_with_approach(axis: torch.Tensor) -> torch.Tensor:
    """A rotation matrix (3, 3) whose third column is the unit vector along `axis`."""
    z = axis / axis.norm()
    helper = torch.tensor([1.0, 0.0, 0.0], dtype=z.dtype)
    if abs(float(z @ helper)) > 0.9:
        helper = torch.tensor([0.0, 1.0, 0.0], dtype=z.dtype)
    x = helper - (helper @ z) * z
    x = x / x.norm()
    y = torch.linalg.cross(z, x)
    return torch.stack([x, y, z], dim=1)


def random_rotations(shape: tuple[int, ...], generator: torch.Generator) -> torch.Tensor:
    """Random proper rotations (*shape, 3, 3) from the QR of Gaussian matrices."""
    q, r = torch.linalg.qr(torch.randn(*shape, 3, 3, dtype=F64, generator=generator))
    q = q * torch.sign(torch.diagonal(r, dim1=-2, dim2=-1))[..., None, :]
    det = torch.linalg.det(q)
    q[..., :, 0] = q[..., :, 0] * det[..., None]
    return q


def gradient(energy, trajectory_of, x: torch.Tensor) -> torch.Tensor:
    """∂(Σ_b energy)/∂x where trajectory_of(x) builds the trajectory from the leaf x."""
    leaf = x.detach().clone().requires_grad_(True)
    (g,) = torch.autograd.grad(energy(trajectory_of(leaf)).sum(), leaf, allow_unused=True)
    return torch.zeros_like(leaf) if g is None else g


# Collision set-up used by the analytic cases: one repeller at the origin.
REPELLER_RADIUS = 0.1
SPHERE_RADIUS = 0.02
BARRIER = 0.15
FLOOR = 0.05


def repeller_collision() -> CollisionEnergy:
    field = UnionField((SphereRepeller((0.0, 0.0, 0.0), REPELLER_RADIUS),))
    return CollisionEnergy(field, barrier=BARRIER, floor=FLOOR)


def sphere_at_clearance(clearances: list[float], direction=(0.6, 0.0, 0.8)) -> torch.Tensor:
    """Sphere centres (B, 1, 1, 3) whose surface clearance from the repeller is each s."""
    unit = torch.tensor(direction, dtype=F64)
    unit = unit / unit.norm()
    rho = torch.tensor(clearances, dtype=F64) + REPELLER_RADIUS + SPHERE_RADIUS
    return (rho[:, None] * unit)[:, None, None, :]


def collision_trajectory(centres: torch.Tensor) -> RobotTrajectory:
    ee = centres[:, :, 0, :].detach().clone()
    radii = torch.full((centres.shape[2],), SPHERE_RADIUS, dtype=F64)
    return make_trajectory(ee, sphere_centres=centres, sphere_radii=radii)


def linear_continuation(s: float) -> float:
    """The tangent of −log(s/d) at s = floor·d, the energy below the floor."""
    return -math.log(FLOOR) + (FLOOR - s / BARRIER) / FLOOR


# ----------------------------------------------------------------------------- gradchecks


def test_collision_gradcheck_over_union_of_repellers():
    """Collision over a UnionField of two repellers has the right float64 gradient w.r.t. the
    sphere centres and radii, with points in the log part and the linear part of the barrier."""
    field = UnionField(
        (SphereRepeller((0.0, 0.0, 0.0), 0.1), SphereRepeller((0.5, 0.1, 0.2), 0.08))
    )
    energy = CollisionEnergy(field, barrier=0.15, floor=0.05)
    # clearances (nearest repeller): 0.05, 0.1, 0.02 (log region), 0.004 and -0.03 (linear region)
    centres = torch.tensor(
        [
            [[[0.0, 0.0, 0.17], [0.0, 0.22, 0.0]]],
            [[[0.5, 0.1, 0.32], [0.004 + 0.12, 0.0, 0.0]]],
            [[[0.5, 0.1 - 0.07, 0.2], [0.3, 0.3, 0.3]]],
        ],
        dtype=F64,
    )  # (B=3, H=1, S=2, 3)
    radii = torch.tensor([0.02, 0.02], dtype=F64, requires_grad=True)
    centres.requires_grad_(True)
    clearance = energy.clearance(collision_trajectory(centres.detach()))
    ratio = clearance / 0.15
    assert bool((((ratio - 1.0).abs() > 1e-3) & ((ratio - 0.05).abs() > 1e-3)).all()), ratio

    def value(c, r):
        ee = c[:, :, 0, :]
        return energy(make_trajectory(ee, sphere_centres=c, sphere_radii=r))

    assert torch.autograd.gradcheck(value, (centres, radii))


@pytest.mark.parametrize("waypoints", ["all", "last"])
def test_attractor_gradcheck(waypoints):
    """Attractor has the right float64 gradient w.r.t. ee_pos, in both waypoints modes."""
    g = torch.Generator().manual_seed(0)
    x = torch.randn(2, 4, 3, dtype=F64, generator=g).requires_grad_(True)
    energy = AttractorEnergy((0.3, -0.2, 0.5), sigma=0.2, waypoints=waypoints)
    assert torch.autograd.gradcheck(lambda p: energy(make_trajectory(p)), (x,))


@pytest.mark.parametrize("waypoints", ["all", "last"])
def test_orientation_gradcheck_pos_and_rot(waypoints):
    """Approach orientation has the right float64 gradient w.r.t. ee_pos and ee_rot."""
    g = torch.Generator().manual_seed(1)
    x = torch.randn(2, 3, 3, dtype=F64, generator=g).requires_grad_(True)
    rot = random_rotations((2, 3), g).requires_grad_(True)
    energy = ApproachOrientationEnergy((0.4, 0.1, 0.6), waypoints=waypoints)
    assert torch.autograd.gradcheck(lambda p, r: energy(make_trajectory(p, ee_rot=r)), (x, rot))


def test_demo_path_gradcheck_with_fixed_alignment():
    """Demo path energy has the right float64 gradient w.r.t. ee_pos; the points sit far from any
    tie of Algorithm 1 so the alignment is the same at every finite-difference probe."""
    path = torch.tensor(
        [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0], [0.3, 0.0, 0.0]], dtype=F64
    )
    x = torch.tensor(
        [
            [
                [0.01, 0.02, 0.0],
                [0.12, -0.01, 0.01],
                [0.19, 0.03, 0.0],
                [0.5, 0.5, 0.5],
                [1.0, 0.0, 0.0],
            ]
        ],
        dtype=F64,
    ).requires_grad_(True)
    energy = DemoPathEnergy(path, sigma=0.05)
    index, matched = monotonic_alignment(x.detach(), path)
    assert index[0, :4].tolist() == [0, 1, 2, 3] and matched[0].tolist() == [True] * 4 + [False]
    assert torch.autograd.gradcheck(lambda p: energy(make_trajectory(p)), (x,))


# ----------------------------------------------------------------------------- attractor


@pytest.mark.parametrize("waypoints", ["all", "last"])
def test_attractor_is_zero_with_zero_gradient_at_target(waypoints):
    """At x = x* for every waypoint the attractor is exactly 0 with zero gradient."""
    target = (0.3, -0.2, 0.5)
    x = torch.tensor(target, dtype=F64).expand(2, 3, 3).clone()
    energy = AttractorEnergy(target, sigma=0.1, waypoints=waypoints)
    assert torch.equal(energy(make_trajectory(x)), torch.zeros(2, dtype=F64))
    assert torch.equal(gradient(energy, make_trajectory, x), torch.zeros_like(x))


def test_attractor_all_value_and_gradient_per_waypoint():
    """'all': value Σ_i ‖x_i − x*‖²/(2σ²), gradient (x_i − x*)/σ² on every waypoint."""
    sigma = 0.2
    target = torch.tensor([0.3, -0.2, 0.5], dtype=F64)
    x = torch.tensor([[[0.3, -0.2, 0.6], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]]], dtype=F64)
    energy = AttractorEnergy(target, sigma=sigma, waypoints="all")
    expected = sum(float(((x[0, i] - target) ** 2).sum()) for i in range(3)) / (2 * sigma**2)
    assert float(energy(make_trajectory(x))) == pytest.approx(expected, rel=1e-12)
    torch.testing.assert_close(
        gradient(energy, make_trajectory, x), (x - target) / sigma**2, rtol=1e-12, atol=0
    )
    # first waypoint: ‖(0, 0, 0.1)‖² / (2·0.04) = 0.125
    assert float(AttractorEnergy(target, sigma)(make_trajectory(x[:, :1]))) == pytest.approx(0.125)


def test_attractor_last_only_last_waypoint_has_gradient():
    """'last': value ‖x_H − x*‖²/(2σ²); earlier waypoints get exactly zero gradient."""
    sigma = 0.1
    target = torch.tensor([0.3, -0.2, 0.5], dtype=F64)
    x = torch.tensor([[[5.0, 5.0, 5.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.5]]], dtype=F64)
    energy = AttractorEnergy(target, sigma=sigma, waypoints="last")
    assert float(energy(make_trajectory(x))) == pytest.approx(0.2**2 / (2 * sigma**2), rel=1e-12)
    g = gradient(energy, make_trajectory, x)
    assert torch.equal(g[:, :2], torch.zeros(1, 2, 3, dtype=F64))
    torch.testing.assert_close(g[:, 2], (x[:, 2] - target) / sigma**2, rtol=1e-12, atol=0)


def test_attractor_per_chunk_targets():
    """A (B, 3) target pulls each chunk to its own target."""
    targets = torch.tensor([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], dtype=F64)
    x = torch.tensor([[[0.0, 0.0, 0.1]], [[1.0, 0.0, 0.0]]], dtype=F64)
    value = AttractorEnergy(targets, sigma=0.1)(make_trajectory(x))
    torch.testing.assert_close(value, torch.tensor([0.5, 0.0], dtype=F64), rtol=1e-12, atol=0)


def test_attractor_rejects_bad_settings():
    """σ ≤ 0 and an unknown waypoints mode are refused with the expected form in the message."""
    with pytest.raises(ValueError, match="sigma must be > 0"):
        AttractorEnergy((0.0, 0.0, 0.0), sigma=0.0)
    for bad in ("first", 0, -2, True, 2.5):
        with pytest.raises(ValueError, match="'all', 'last' or an int k >= 1"):
            AttractorEnergy((0.0, 0.0, 0.0), waypoints=bad)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- collision


def test_collision_clearance_is_distance_minus_both_radii():
    """clearance = ‖c − centre‖ − r_repeller − r_sphere."""
    centres = sphere_at_clearance([0.03, -0.05, 0.4])
    clearance = repeller_collision().clearance(collision_trajectory(centres))
    torch.testing.assert_close(
        clearance.flatten(), torch.tensor([0.03, -0.05, 0.4], dtype=F64), rtol=0, atol=1e-10
    )


def test_collision_is_minus_log_inside_barrier():
    """For floor·d < s < d the energy is −log(s/d), with gradient −(1/s)·unit(c − centre)."""
    clearances = [0.008, 0.01, 0.05, 0.1, 0.149]
    centres = sphere_at_clearance(clearances)
    energy = repeller_collision()
    expected = torch.tensor([-math.log(s / BARRIER) for s in clearances], dtype=F64)
    torch.testing.assert_close(
        energy(collision_trajectory(centres)), expected, rtol=1e-9, atol=1e-10
    )
    g = gradient(energy, collision_trajectory, centres)
    unit = centres / centres.norm(dim=-1, keepdim=True)
    s = torch.tensor(clearances, dtype=F64)[:, None, None, None]
    torch.testing.assert_close(g, -unit / s, rtol=1e-9, atol=1e-12)


def test_collision_is_exactly_zero_beyond_barrier():
    """For s > d the energy and its gradient are exactly 0."""
    centres = sphere_at_clearance([0.1501, 0.3, 10.0])
    energy = repeller_collision()
    assert torch.equal(energy(collision_trajectory(centres)), torch.zeros(3, dtype=F64))
    assert torch.equal(gradient(energy, collision_trajectory, centres), torch.zeros_like(centres))


def test_collision_continues_linearly_below_floor():
    """Below s = floor·d (touching, inside, at the repeller centre) the energy is finite and
    equals the tangent −log(floor) + (floor − s/d)/floor: slope −1/(floor·d) in s."""
    clearances = [0.005, 0.0, -0.01, -0.1]  # -0.1: sphere centre 0.02 m from repeller centre
    centres = sphere_at_clearance(clearances)
    energy = repeller_collision()
    value = energy(collision_trajectory(centres))
    expected = torch.tensor([linear_continuation(s) for s in clearances], dtype=F64)
    torch.testing.assert_close(value, expected, rtol=1e-9, atol=1e-9)
    # the gradient pushes outwards with the constant slope
    g = gradient(energy, collision_trajectory, centres)
    unit = centres / centres.norm(dim=-1, keepdim=True)
    # (rtol: the repeller's norm is softened by sqrt(‖v‖² + 1e-12), 1e-9 relative at 0.02 m)
    torch.testing.assert_close(g, -unit / (FLOOR * BARRIER), rtol=1e-8, atol=0)
    # finite difference in s between two points deep inside
    slope = (float(value[3]) - float(value[2])) / (-0.1 - (-0.01))
    assert slope == pytest.approx(-1.0 / (FLOOR * BARRIER), rel=1e-7)


def test_collision_at_repeller_centre_is_finite():
    """A sphere centred exactly on the repeller centre: finite energy on the linear continuation."""
    centres = torch.zeros(1, 1, 1, 3, dtype=F64)
    energy = repeller_collision()
    value = energy(collision_trajectory(centres))
    s = 1e-6 - REPELLER_RADIUS - SPHERE_RADIUS  # the repeller's norm is softened by sqrt(1e-12)
    assert float(value) == pytest.approx(linear_continuation(s), rel=1e-9)
    assert bool(torch.isfinite(gradient(energy, collision_trajectory, centres)).all())


def test_collision_is_continuous_at_floor():
    """The log part and its linear continuation meet at s = floor·d."""
    kink = FLOOR * BARRIER
    centres = sphere_at_clearance([kink - 1e-9, kink, kink + 1e-9])
    value = repeller_collision()(collision_trajectory(centres))
    assert float(value[1]) == pytest.approx(-math.log(FLOOR), rel=1e-9)
    assert float((value[0] - value[2]).abs()) < 1e-5


def test_collision_sums_over_waypoints_and_spheres_with_min_over_repellers():
    """The energy is Σ over (H, S) of the per-sphere barrier, each sphere with its own radius,
    against the nearest of several repellers (checked against a direct computation)."""
    repellers = [((0.0, 0.0, 0.0), 0.1), ((0.4, 0.0, 0.0), 0.05)]
    field = UnionField(tuple(SphereRepeller(c, r) for c, r in repellers))
    energy = CollisionEnergy(field, barrier=0.2, floor=0.1)
    centres = torch.tensor(
        [[[[0.0, 0.15, 0.0], [0.3, 0.0, 0.0]], [[0.2, 0.0, 0.0], [0.0, 0.0, 0.5]]]], dtype=F64
    )  # (1, 2, 2, 3)
    radii = torch.tensor([0.01, 0.03], dtype=F64)
    trajectory = make_trajectory(centres[:, :, 0], sphere_centres=centres, sphere_radii=radii)

    def barrier(s: float) -> float:
        ratio = s / 0.2
        if ratio >= 1.0:
            return 0.0
        if ratio >= 0.1:
            return -math.log(ratio)
        return -math.log(0.1) + (0.1 - ratio) / 0.1

    total = 0.0
    for h in range(2):
        for k in range(2):
            c = centres[0, h, k]
            distance = min(float((c - torch.tensor(p, dtype=F64)).norm()) - r for p, r in repellers)
            total += barrier(distance - float(radii[k]))
    assert float(energy(trajectory)) == pytest.approx(total, rel=1e-9)


def test_union_field_is_minimum_and_empty_union_is_far():
    """UnionField is the minimum of its fields; with none, NO_OBSTACLE_DISTANCE (energy 0)."""
    a, b = SphereRepeller((0.0, 0.0, 0.0), 0.1), SphereRepeller((1.0, 0.0, 0.0), 0.2)
    points = torch.tensor([[0.3, 0.0, 0.0], [0.7, 0.0, 0.0], [0.5, 2.0, 0.0]], dtype=F64)
    torch.testing.assert_close(UnionField((a, b))(points), torch.minimum(a(points), b(points)))
    assert float(a(points)[0]) == pytest.approx(0.2, abs=1e-10)
    empty = UnionField(())
    assert torch.equal(empty(points), torch.full((3,), NO_OBSTACLE_DISTANCE, dtype=F64))
    traj = collision_trajectory(points[:, None, None, :])
    assert torch.equal(CollisionEnergy(empty)(traj), torch.zeros(3, dtype=F64))


def test_collision_rejects_bad_settings():
    """barrier ≤ 0 and floor outside (0, 1) are refused."""
    field = UnionField(())
    with pytest.raises(ValueError, match="barrier"):
        CollisionEnergy(field, barrier=0.0)
    for floor in (0.0, 1.0, -0.1):
        with pytest.raises(ValueError, match="floor"):
            CollisionEnergy(field, floor=floor)


# ----------------------------------------------------------------------------- orientation


def orientation_value(approach: list[float], ee=(0.0, 0.0, 0.0), target=(0.0, 0.0, 1.0)) -> float:
    rot = frame_with_approach(torch.tensor(approach, dtype=F64))[None, None]
    x = torch.tensor(ee, dtype=F64)[None, None]
    energy = ApproachOrientationEnergy(target)
    return float(energy(make_trajectory(x, ee_rot=rot)))


def test_orientation_zero_pointing_at_target_two_opposite_one_at_right_angle():
    """1 − r·r*: 0 when R[:, 2] points at the target, 2 opposite, 1 at 90° (ε-softening: the
    unit r* is scaled by D/sqrt(D² + ε²), here D = 1 m, ε = 1e-3 m)."""
    shrink = 1.0 / math.sqrt(1.0 + 1e-6)
    assert orientation_value([0.0, 0.0, 1.0]) == pytest.approx(1.0 - shrink, abs=1e-15)
    assert orientation_value([0.0, 0.0, 1.0]) < 1e-6
    assert orientation_value([0.0, 0.0, -1.0]) == pytest.approx(1.0 + shrink, abs=1e-15)
    assert orientation_value([1.0, 0.0, 0.0]) == pytest.approx(1.0, abs=1e-15)
    assert orientation_value([0.0, -1.0, 0.0]) == pytest.approx(1.0, abs=1e-15)
    # 60° off the target direction: 1 − cos 60° = 0.5 (up to the softening)
    off = [math.sin(math.pi / 3), 0.0, math.cos(math.pi / 3)]
    assert orientation_value(off) == pytest.approx(0.5, abs=1e-6)


def test_orientation_reads_the_third_column_not_the_third_row():
    """R = Rx(90°) has third column (0, −1, 0) and third row (0, 1, 0): with the target along −y
    the approach axis R[:, 2] points at it (energy ≈ 0)."""
    rot = torch.tensor([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], dtype=F64)
    x = torch.zeros(1, 1, 3, dtype=F64)
    value = ApproachOrientationEnergy((0.0, -1.0, 0.0))(make_trajectory(x, ee_rot=rot[None, None]))
    assert float(value) == pytest.approx(0.0, abs=1e-6)


def test_orientation_uses_direction_from_ee_to_target():
    """r* = (x* − x)/‖x* − x‖: with the target below the end effector, pointing down is 0."""
    value = orientation_value([0.0, 0.0, -1.0], ee=(0.2, 0.3, 0.9), target=(0.2, 0.3, 0.4))
    assert value == pytest.approx(0.0, abs=1e-5)


def test_orientation_last_mode_ignores_earlier_waypoints():
    """'last' scores only the final waypoint; earlier waypoints get zero gradient."""
    down = frame_with_approach(torch.tensor([0.0, 0.0, -1.0], dtype=F64))
    up = frame_with_approach(torch.tensor([0.0, 0.0, 1.0], dtype=F64))
    rot = torch.stack([down, up])[None].clone()
    x = torch.zeros(1, 2, 3, dtype=F64)
    energy = ApproachOrientationEnergy((0.0, 0.0, 1.0), waypoints="last")
    assert float(energy(make_trajectory(x, ee_rot=rot))) < 1e-6
    g = gradient(energy, lambda r: make_trajectory(x, ee_rot=r), rot)
    assert torch.equal(g[:, 0], torch.zeros(1, 3, 3, dtype=F64))
    assert float(g[:, 1].abs().sum()) > 0
    both = ApproachOrientationEnergy((0.0, 0.0, 1.0), waypoints="all")
    assert float(both(make_trajectory(x, ee_rot=rot))) == pytest.approx(2.0, abs=1e-5)


# ----------------------------------------------------------------------------- demo path


def line_path(count: int, spacing: float) -> torch.Tensor:
    """count points along x, spacing apart, starting at the origin: (count, 3)."""
    xs = torch.arange(count, dtype=F64) * spacing
    return torch.stack([xs, torch.zeros_like(xs), torch.zeros_like(xs)], -1)


def demo_energy_by_hand(x: torch.Tensor, path: torch.Tensor, pairs, sigma: float) -> float:
    """Σ over the (waypoint, reference) pairs of ‖x_i − h_k‖² / (2σ²), for one chunk x (H, 3)."""
    return sum(float(((x[i] - path[k]) ** 2).sum()) for i, k in pairs) / (2 * sigma**2)


def test_alignment_identical_paths_match_index_to_index():
    """A chunk that follows the reference point for point matches i to i with energy 0."""
    path = line_path(5, 0.05)
    index, matched = monotonic_alignment(path[None], path)
    assert index.tolist() == [[0, 1, 2, 3, 4]] and matched.all()
    assert float(DemoPathEnergy(path)(make_trajectory(path[None].clone()))) == 0.0


def test_alignment_robot_at_half_speed():
    """Strict form: robot steps 0.01 m, human 0.02 m: each waypoint must consume a new reference
    point (j ← k + 1), the nearest remaining one is h_i, so i matches i and lags by 0.01·i."""
    path = line_path(8, 0.02)
    x = line_path(5, 0.01)[None]
    index, matched = monotonic_alignment(x, path, alignment="strict")
    assert index.tolist() == [[0, 1, 2, 3, 4]] and matched.all()
    sigma = 0.05
    expected = demo_energy_by_hand(x[0], path, [(i, i) for i in range(5)], sigma)
    assert expected == pytest.approx(sum((0.01 * i) ** 2 for i in range(5)) / (2 * sigma**2))
    value = DemoPathEnergy(path, sigma, alignment="strict")(make_trajectory(x.clone()))
    assert float(value) == pytest.approx(expected, rel=1e-12)


def test_alignment_robot_at_double_speed_skips_reference_points():
    """Robot steps 0.04 m, human 0.02 m: waypoint i matches h_2i (matching is by place)."""
    path = line_path(9, 0.02)
    x = line_path(5, 0.04)[None] + torch.tensor([0.0, 0.001, 0.0], dtype=F64)
    index, matched = monotonic_alignment(x, path)
    assert index.tolist() == [[0, 2, 4, 6, 8]] and matched.all()
    value = DemoPathEnergy(path, 0.05)(make_trajectory(x.clone()))
    assert float(value) == pytest.approx(5 * 0.001**2 / (2 * 0.05**2), rel=1e-9)


def test_alignment_short_reference_is_exhausted():
    """M = 3 < H = 5: waypoints 0..2 match, 3 and 4 stay unmatched, with zero gradient."""
    path = line_path(3, 0.1)
    x = torch.tensor(
        [[[0.0, 0.01, 0.0], [0.1, 0.02, 0.0], [0.2, 0.0, 0.03], [0.5, 0.5, 0.5], [0.9, 0.0, 0.0]]],
        dtype=F64,
    )
    index, matched = monotonic_alignment(x, path)
    assert matched.tolist() == [[True, True, True, False, False]]
    assert index[0, :3].tolist() == [0, 1, 2]
    sigma = 0.05
    energy = DemoPathEnergy(path, sigma)
    expected = demo_energy_by_hand(x[0], path, [(0, 0), (1, 1), (2, 2)], sigma)
    assert float(energy(make_trajectory(x))) == pytest.approx(expected, rel=1e-12)
    g = gradient(energy, make_trajectory, x)
    assert torch.equal(g[0, 3:], torch.zeros(2, 3, dtype=F64))
    torch.testing.assert_close(g[0, :3], (x[0, :3] - path) / sigma**2, rtol=1e-12, atol=0)


def test_alignment_is_monotonic():
    """A waypoint near an earlier reference point cannot match backwards: after x_0 takes h_2,
    x_1 (sitting on h_0) must take the nearest of h_3.. and x_2 (on h_1) nothing is left."""
    path = line_path(4, 0.1)
    x = torch.tensor([[[0.2, 0.0, 0.0], [0.0, 0.0, 0.0], [0.1, 0.0, 0.0]]], dtype=F64)
    index, matched = monotonic_alignment(x, path, alignment="strict")
    assert matched.tolist() == [[True, True, False]]
    assert index[0, :2].tolist() == [2, 3]
    value = DemoPathEnergy(path, 0.1, alignment="strict")(make_trajectory(x))
    assert float(value) == pytest.approx(0.3**2 / (2 * 0.1**2), rel=1e-12)


def test_alignment_start_index_skips_earlier_points():
    """With progress j = 2 the first waypoint (on h_0) matches h_2, not h_0."""
    path = line_path(5, 0.1)
    x = torch.tensor([[[0.0, 0.0, 0.0], [0.31, 0.0, 0.0]]], dtype=F64)
    index, matched = monotonic_alignment(x, path, start=2)
    assert index.tolist() == [[2, 3]] and matched.all()
    sigma = 0.1
    value = DemoPathEnergy(path, sigma, progress=2)(make_trajectory(x))
    expected = (0.2**2 + 0.01**2) / (2 * sigma**2)
    assert float(value) == pytest.approx(expected, rel=1e-9)
    # progress = M: nothing left to match, energy 0
    done = DemoPathEnergy(path, sigma, progress=5)(make_trajectory(x))
    assert float(done) == 0.0


def test_advance_progress_after_executing_part_of_a_chunk():
    """Executing waypoints matched to h_0, h_2, h_3 moves progress to 4; the next chunk aligns
    from there; nothing executed, or nothing left, keeps the progress."""
    path = line_path(8, 0.1)
    executed = torch.tensor([[0.0, 0.0, 0.0], [0.19, 0.0, 0.0], [0.3, 0.01, 0.0]], dtype=F64)
    progress = advance_progress(path, executed, 0, alignment="strict")
    assert progress == 4
    replan = torch.tensor([[[0.3, 0.0, 0.0], [0.5, 0.0, 0.0]]], dtype=F64)
    index, _ = monotonic_alignment(replan, path, progress, alignment="strict")
    assert index.tolist() == [[4, 5]]
    assert advance_progress(path, executed, 6, alignment="strict") == 8  # from 6: matched h_6, h_7
    assert advance_progress(path, executed[:0], 3, alignment="strict") == 3
    assert advance_progress(path, executed, 8, alignment="strict") == 8


def test_alignment_one_point_path():
    """M = 1: only the first waypoint matches (h_0); the energy is ‖x_0 − h_0‖²/(2σ²)."""
    path = torch.tensor([[0.1, 0.2, 0.3]], dtype=F64)
    x = torch.tensor([[[0.0, 0.0, 0.0], [0.1, 0.2, 0.3], [1.0, 1.0, 1.0]]], dtype=F64)
    index, matched = monotonic_alignment(x, path)
    assert matched.tolist() == [[True, False, False]] and int(index[0, 0]) == 0
    sigma = 0.05
    value = DemoPathEnergy(path, sigma)(make_trajectory(x))
    assert float(value) == pytest.approx(0.14 / (2 * sigma**2), rel=1e-12)


def test_alignment_batch_chunks_aligned_independently():
    """Two chunks in one batch get their own alignment, the same as aligning each alone."""
    path = line_path(6, 0.1)
    x = torch.tensor(
        [
            [[0.0, 0.0, 0.0], [0.1, 0.0, 0.0], [0.2, 0.0, 0.0]],
            [[0.41, 0.0, 0.0], [0.0, 0.0, 0.0], [0.52, 0.0, 0.0]],
        ],
        dtype=F64,
    )
    index, matched = monotonic_alignment(x, path, alignment="strict")
    assert index[0].tolist() == [0, 1, 2] and matched[0].all()
    assert matched[1].tolist() == [True, True, False] and index[1, :2].tolist() == [4, 5]
    for b in range(2):
        alone_index, alone_matched = monotonic_alignment(x[b : b + 1], path, alignment="strict")
        assert torch.equal(alone_matched[0], matched[b])
        assert torch.equal(alone_index[0][alone_matched[0]], index[b][matched[b]])
    sigma = 0.1
    value = DemoPathEnergy(path, sigma, alignment="strict")(make_trajectory(x))
    expected_1 = demo_energy_by_hand(x[1], path, [(0, 4), (1, 5)], sigma)
    torch.testing.assert_close(
        value, torch.tensor([0.0, expected_1], dtype=F64), rtol=1e-12, atol=1e-15
    )


def test_demo_path_gradient_on_matched_waypoints():
    """∂E/∂x_i = (x_i − h_k(i))/σ² on matched waypoints, 0 elsewhere."""
    path = line_path(4, 0.1)
    x = torch.tensor([[[0.01, 0.0, 0.0], [0.3, 0.05, 0.0], [0.2, 0.0, 0.0]]], dtype=F64)
    sigma = 0.05
    g = gradient(DemoPathEnergy(path, sigma), make_trajectory, x)
    expected = torch.zeros_like(x)
    expected[0, 0] = (x[0, 0] - path[0]) / sigma**2  # h_0
    expected[0, 1] = (x[0, 1] - path[3]) / sigma**2  # h_3 (nearest of h_1..h_3)
    torch.testing.assert_close(g, expected, rtol=1e-12, atol=0)  # x_2: reference exhausted


def test_demo_path_rejects_bad_settings():
    """σ ≤ 0, progress outside [0, M] and an empty path are refused."""
    path = line_path(3, 0.1)
    with pytest.raises(ValueError, match="sigma"):
        DemoPathEnergy(path, sigma=-0.1)
    with pytest.raises(ValueError, match="progress"):
        DemoPathEnergy(path, progress=4)
    with pytest.raises(ValueError, match="M >= 1"):
        monotonic_alignment(torch.zeros(1, 2, 3, dtype=F64), torch.zeros(0, 3, dtype=F64))


# ----------------------------------------------------------------------------- guidance


def sample_trajectory() -> RobotTrajectory:
    g = torch.Generator().manual_seed(3)
    x = 0.3 * torch.randn(2, 4, 3, dtype=F64, generator=g)
    centres = x[:, :, None, :] + 0.05 * torch.randn(2, 4, 2, 3, dtype=F64, generator=g)
    radii = torch.tensor([0.03, 0.05], dtype=F64)
    return make_trajectory(x, random_rotations((2, 4), g), centres, radii)


def sample_energies():
    field = UnionField((SphereRepeller((0.1, 0.0, 0.1), 0.1),))
    return {
        "collision": CollisionEnergy(field, barrier=0.3),
        "target": AttractorEnergy((0.2, 0.2, 0.2), 0.1),
        "approach": ApproachOrientationEnergy((0.2, 0.2, 0.2), "last"),
        "demo": DemoPathEnergy(line_path(6, 0.05), 0.05),
    }


def test_guidance_total_is_weighted_sum_and_terms_unweighted():
    """total = Σ λ_i L_i; each reported term is its own unweighted L_i."""
    trajectory = sample_trajectory()
    energies = sample_energies()
    weights = {"collision": 0.02, "target": 5.0, "approach": 0.1, "demo": 3.0}
    guidance = Guidance([Term(name, weights[name], e) for name, e in energies.items()])
    value = guidance(trajectory)
    assert list(value.terms) == list(energies)
    expected_total = torch.zeros(2, dtype=F64)
    for name, energy in energies.items():
        direct = energy(trajectory)
        torch.testing.assert_close(value.terms[name], direct, rtol=0, atol=0)
        expected_total = expected_total + weights[name] * direct
    assert bool((value.terms["collision"] > 0).all()) and bool((value.terms["demo"] > 0).all())
    torch.testing.assert_close(value.total, expected_total, rtol=1e-14, atol=0)


def test_guidance_gradient_is_weighted_sum_of_gradients():
    """∇ total = Σ λ_i ∇L_i w.r.t. the end-effector points and the sphere centres."""
    base = sample_trajectory()
    energies = sample_energies()
    weights = {"collision": 2.0, "target": 0.5, "approach": 1.5, "demo": 0.25}
    guidance = Guidance([Term(n, weights[n], e) for n, e in energies.items()])

    def grads(energy) -> tuple[torch.Tensor, torch.Tensor]:
        ee = base.ee_pos.clone().requires_grad_(True)
        centres = base.sphere_centres.clone().requires_grad_(True)
        leaf = RobotTrajectory(ee, base.ee_rot, centres, base.sphere_radii, base.gripper)
        g_ee, g_c = torch.autograd.grad(energy(leaf).sum(), (ee, centres), allow_unused=True)
        zero = torch.zeros_like
        return (zero(ee) if g_ee is None else g_ee, zero(centres) if g_c is None else g_c)

    total_ee, total_c = grads(lambda t: guidance(t).total)
    parts = {n: grads(e) for n, e in energies.items()}
    expected_ee = sum(weights[n] * parts[n][0] for n in energies)
    expected_c = sum(weights[n] * parts[n][1] for n in energies)
    assert float(parts["collision"][1].abs().sum()) > 0
    torch.testing.assert_close(total_ee, expected_ee, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(total_c, expected_c, rtol=1e-12, atol=1e-12)


def test_guidance_zero_weight_term_reported_but_not_added():
    """A λ = 0 term is still reported unweighted but adds nothing to the total."""
    trajectory = sample_trajectory()
    target = AttractorEnergy((9.0, 9.0, 9.0), 0.01)
    guidance = Guidance([Term("far", 0.0, target), Term("near", 1.0, AttractorEnergy((0, 0, 0)))])
    value = guidance(trajectory)
    torch.testing.assert_close(value.terms["far"], target(trajectory), rtol=0, atol=0)
    assert bool((value.terms["far"] > 1e5).all())
    torch.testing.assert_close(value.total, AttractorEnergy((0, 0, 0))(trajectory), rtol=0, atol=0)


def test_guidance_rejects_duplicate_names():
    """Two terms with one name are refused, naming the names."""
    energy = AttractorEnergy((0.0, 0.0, 0.0))
    with pytest.raises(ValueError, match="unique"):
        Guidance([Term("a", 1.0, energy), Term("b", 1.0, energy), Term("a", 2.0, energy)])


def test_empty_guidance_is_zero():
    """No terms: total 0 for every chunk."""
    value = Guidance([])(sample_trajectory())
    assert torch.equal(value.total, torch.zeros(2, dtype=F64)) and value.terms == {}


# ----------------------------------------------------------------------------- descent


def descend(energy, trajectory_of, x: torch.Tensor, step: float) -> tuple[float, float]:
    """Energy before and after one gradient step x ← x − step·∇E on the points."""
    before = float(energy(trajectory_of(x)).sum())
    after_x = x - step * gradient(energy, trajectory_of, x)
    return before, float(energy(trajectory_of(after_x)).sum())


def test_descent_step_lowers_attractor():
    """x ← x − η∇E moves every waypoint towards the target: lower attractor energy."""
    x = torch.tensor([[[0.5, 0.1, 0.0], [0.0, 0.4, 0.3]]], dtype=F64)
    before, after = descend(AttractorEnergy((0.2, 0.2, 0.2), 0.1), make_trajectory, x, 1e-3)
    assert after < before - 1e-3


def test_descent_step_lowers_collision_with_repeller():
    """A step on the sphere centres pushes them out of the repeller's barrier, in both regimes."""
    centres = sphere_at_clearance([0.03, 0.1, -0.05, 0.002])
    before, after = descend(repeller_collision(), collision_trajectory, centres, 1e-4)
    assert after < before - 1e-3


def test_descent_step_lowers_orientation():
    """A step on the end-effector points (and one on the rotations) lowers the orientation term."""
    g = torch.Generator().manual_seed(5)
    x = torch.randn(2, 3, 3, dtype=F64, generator=g)
    rot = random_rotations((2, 3), g)
    energy = ApproachOrientationEnergy((0.4, 0.1, 0.6))
    before, after = descend(energy, lambda p: make_trajectory(p, ee_rot=rot), x, 1e-2)
    assert after < before - 1e-4
    before, after = descend(energy, lambda r: make_trajectory(x, ee_rot=r), rot, 1e-2)
    assert after < before - 1e-4


def test_descent_step_lowers_demo_path():
    """A step on the points pulls the matched waypoints onto the reference."""
    path = line_path(6, 0.05)
    x = torch.tensor([[[0.0, 0.02, 0.0], [0.06, -0.03, 0.01], [0.1, 0.0, 0.04]]], dtype=F64)
    before, after = descend(DemoPathEnergy(path, 0.05), make_trajectory, x, 1e-4)
    assert after < before - 1e-3


# ----------------------------------------------------------------------------- alignment window
def _out_and_back() -> torch.Tensor:
    """A reach in along x and back out: the end lies beside the start."""
    out = torch.stack([torch.linspace(0.0, 0.2, 21), torch.zeros(21), torch.zeros(21)], dim=1)
    back = out.flip(0)[1:] + torch.tensor([0.0, 0.01, 0.0])
    return torch.cat([out, back]).double()


def test_alignment_without_window_cuts_a_returning_path_short():
    path = _out_and_back()
    near_start = torch.tensor([[[0.0, 0.012, 0.0], [0.01, 0.012, 0.0]]], dtype=torch.float64)
    index, _ = monotonic_alignment(near_start, path)
    assert int(index[0, 0]) > 30  # matched the way back, skipping the reach


def test_alignment_window_keeps_to_the_stretch_ahead():
    path = _out_and_back()
    near_start = torch.tensor([[[0.0, 0.012, 0.0], [0.01, 0.012, 0.0]]], dtype=torch.float64)
    index, matched = monotonic_alignment(near_start, path, window=0.05)
    assert matched.all()
    assert index[0].tolist() == [0, 1]
    # The window is a length along the path: the match may advance at most that far.
    far = torch.tensor([[[0.2, 0.0, 0.0]]], dtype=torch.float64)
    index, _ = monotonic_alignment(far, path, start=3, window=0.05)
    arc = (path[1:] - path[:-1]).norm(dim=-1).cumsum(0)
    assert float(arc[int(index[0, 0]) - 1] - arc[2]) <= 0.05 + 1e-12
    assert int(index[0, 0]) == 8  # 3 + 0.05 m / 0.01 m


def test_advance_progress_and_energy_honour_the_window():
    path = _out_and_back()
    executed = torch.tensor([[0.0, 0.011, 0.0], [0.005, 0.011, 0.0]], dtype=torch.float64)
    assert advance_progress(path, executed, 0) > 30
    assert advance_progress(path, executed, 0, window=0.05) <= 2
    with pytest.raises(ValueError, match="window"):
        DemoPathEnergy(path, window=0.0)
