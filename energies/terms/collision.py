"""Collision: a log barrier on the distance from each collision sphere's surface to the scene."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import torch
from torch import Tensor

from energies.field import DistanceField
from energies.trajectory import RobotTrajectory

# The Panda's sphere groups, by the link each sphere rides on. A group gets its own barrier
# distance and weight, as the paper's reference code gives the fingertip and the wrist their own.
SPHERE_GROUPS: dict[str, tuple[str, ...]] = {
    "fingers": ("panda_leftfinger", "panda_rightfinger"),
    "hand": ("panda_hand",),
    "wrist": ("panda_link6", "panda_link7"),
    "arm": (
        "panda_link0",
        "panda_link1",
        "panda_link2",
        "panda_link3",
        "panda_link4",
        "panda_link5",
    ),
}
GROUP_NAMES = tuple(SPHERE_GROUPS)


@dataclass(frozen=True)
class GroupBarrier:
    """One sphere group's barrier distance d (metres) and weight (a factor on its spheres' L_C)."""

    barrier: float
    weight: float = 1.0


def group_of_link(link: str) -> str:
    for group, links in SPHERE_GROUPS.items():
        if link in links:
            return group
    raise ValueError(f"link {link!r} is in no sphere group; groups: {SPHERE_GROUPS}")


def per_sphere(
    sphere_links: Sequence[str], groups: Mapping[str, GroupBarrier], default_barrier: float
) -> tuple[Tensor, Tensor]:
    """(S,) barrier distances and (S,) weights for spheres on `sphere_links` (Panda.sphere_links);
    a group not in `groups` keeps `default_barrier` and weight 1."""
    unknown = set(groups) - set(GROUP_NAMES)
    if unknown:
        raise ValueError(f"sphere groups must be among {GROUP_NAMES}, got {sorted(unknown)}")
    fallback = GroupBarrier(default_barrier, 1.0)
    chosen = [groups.get(group_of_link(link), fallback) for link in sphere_links]
    barriers = torch.tensor([g.barrier for g in chosen], dtype=torch.float64)
    weights = torch.tensor([g.weight for g in chosen], dtype=torch.float64)
    return barriers, weights


@dataclass(frozen=True)
class PlaneField:
    """A support surface, the plane z = height: signed distance z − height (below is negative)."""

    height: float

    def __call__(self, points: Tensor) -> Tensor:
        return points[..., 2] - self.height


@dataclass(frozen=True)
class CollisionEnergy:
    """Σ over waypoints and spheres of w_s L_C(s), s = SDF(c) − r the sphere surface's clearance.

    L_C = −log(s/d) for 0 < s < d and 0 beyond the barrier d. Below s = floor·d (touching, or
    inside an obstacle) the barrier continues along its tangent, −log(floor) + (floor − s/d)/floor,
    so the energy stays finite, its gradient keeps pushing outwards, and nothing is NaN.
    `barrier` is one d for every sphere or (S,) per sphere; `weights` (S,) are the spheres'
    factors w_s (1 when None); per_sphere() makes both from sphere groups.
    """

    field: DistanceField
    barrier: float | Tensor = 0.15  # d, metres
    floor: float = 0.05  # fraction of d where the log turns linear
    weights: Tensor | None = None

    def __post_init__(self) -> None:
        if not bool((torch.as_tensor(self.barrier) > 0).all()):
            raise ValueError(f"CollisionEnergy.barrier must be > 0 metres, got {self.barrier}")
        if not 0 < self.floor < 1:
            raise ValueError(f"CollisionEnergy.floor must be in (0, 1), got {self.floor}")
        if self.weights is not None and not bool((self.weights >= 0).all()):
            raise ValueError("CollisionEnergy.weights must be >= 0")

    def clearance(self, trajectory: RobotTrajectory) -> Tensor:
        """(B, H, S) distance from each sphere's surface to the nearest obstacle (metres)."""
        return self.field(trajectory.sphere_centres) - trajectory.sphere_radii

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        clearance = self.clearance(trajectory)
        barrier = torch.as_tensor(self.barrier, dtype=clearance.dtype, device=clearance.device)
        ratio = clearance / barrier
        log_part = -torch.log(ratio.clamp(min=self.floor, max=1.0))
        linear = torch.relu(self.floor - ratio) / self.floor
        per_point = log_part + linear
        if self.weights is not None:
            per_point = per_point * self.weights.to(per_point)
        return per_point.flatten(1).sum(-1)
