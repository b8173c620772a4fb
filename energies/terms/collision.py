"""Collision: a log barrier on the distance from each collision sphere's surface to the scene."""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

import torch
from torch import Tensor

from energies.field import DistanceField
from energies.robot import read_collision_spheres
from energies.terms.inputs import BuildInputs
from energies.trajectory import RobotTrajectory
from energies.validation import Form, Keyed, NonNegative, Number, OneOf, Positive, Text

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


# ------------------------------------------------------------------------ the config entries
@dataclass(frozen=True)
class GroupConfig:
    name: Annotated[
        str,
        OneOf(GROUP_NAMES),
        Form(f"a sphere group, one of {{{', '.join(GROUP_NAMES)}}}"),
    ]
    barrier: Positive
    weight: NonNegative = 1.0


# In the file, groups are an object keyed by group name: {"fingers": {"barrier": 0.05}, ...}
Groups = Annotated[
    tuple[GroupConfig, ...],
    Keyed("name"),
    Form(f"an object keyed by sphere group ({', '.join(GROUP_NAMES)})"),
]


@dataclass(frozen=True)
class CollisionTerm:
    """The collision barrier's entry in a guidance config (kind "collision"): the scene field."""

    name: Text = "collision"
    weight: NonNegative = 0.02
    barrier: Positive = 0.15
    groups: Groups = ()
    kind: Literal["collision"] = "collision"


@dataclass(frozen=True)
class SupportTerm:
    """The support plane's entry (kind "support"): the same barrier on the plane z = height."""

    name: Text = "support"
    weight: NonNegative = 1.0
    height: Number | None = None  # the support plane's z; None: the scene's table top
    barrier: Positive = 0.05
    groups: Groups = ()
    kind: Literal["support"] = "support"


@functools.cache  # read from the package's data file once: every re-plan builds a guidance
def panda_sphere_links() -> tuple[str, ...]:
    """The link of each of the Panda's 61 spheres, in Panda.sphere_links order."""
    return tuple(link for link, rows in read_collision_spheres().items() for _ in rows)


def _barrier(
    t: CollisionTerm | SupportTerm, field: DistanceField, sphere_links: tuple[str, ...] | None
) -> CollisionEnergy:
    if not t.groups:
        return CollisionEnergy(field, barrier=t.barrier)
    links = panda_sphere_links() if sphere_links is None else sphere_links
    groups = {g.name: GroupBarrier(g.barrier, g.weight) for g in t.groups}
    barriers, weights = per_sphere(links, groups, t.barrier)
    return CollisionEnergy(field, barrier=barriers, weights=weights)


def build_collision(term: CollisionTerm, inputs: BuildInputs) -> CollisionEnergy:
    return _barrier(term, inputs.field, inputs.sphere_links)


def build_support(term: SupportTerm, inputs: BuildInputs) -> CollisionEnergy:
    height = term.height if term.height is not None else inputs.support_height
    if height is None:
        raise ValueError(
            f"support term {term.name!r} has height null and no support_height was given"
        )
    return _barrier(term, PlaneField(height), inputs.sphere_links)
