"""Semantic attractor: pulls the end effector to a target point."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Annotated, Literal

import torch
from torch import Tensor

from energies.terms.inputs import BuildInputs
from energies.trajectory import RobotTrajectory
from energies.validation import AtLeastOne, Form, NonNegative, Positive, Text, Vec3

# "all" sums over every waypoint, "last" takes the final one, an int k sums over the first k (the
# paper's reference code attracts its first 10: the near future, not where the chunk ends).
Waypoints = Literal["all", "last"] | int
WaypointsField = Annotated[
    Literal["all", "last"] | AtLeastOne,
    Form('"all", "last" or an integer k >= 1 (the first k)'),
]


def target_tensor(target: Sequence[float] | Tensor, like: Tensor) -> Tensor:
    """(3,) or (B, 3) target on the trajectory's dtype and device, broadcastable to (B, 1, 3)."""
    value = torch.as_tensor(target, dtype=like.dtype, device=like.device)
    if value.shape[-1] != 3 or value.ndim > 2:
        raise ValueError(f"target must be (3,) or (B, 3), got shape {tuple(value.shape)}")
    return value.reshape(-1, 1, 3)


def check_waypoints(waypoints: Waypoints, where: str) -> None:
    if isinstance(waypoints, bool) or not (
        waypoints in ("all", "last") or (isinstance(waypoints, int) and waypoints >= 1)
    ):
        raise ValueError(f"{where} must be 'all', 'last' or an int k >= 1, got {waypoints!r}")


def select_waypoints(values: Tensor, waypoints: Waypoints) -> Tensor:
    """Sums (B, H) over every waypoint or the first k, or takes the last one."""
    if waypoints == "all":
        return values.sum(-1)
    if waypoints == "last":
        return values[:, -1]
    check_waypoints(waypoints, "waypoints")
    return values[:, : int(waypoints)].sum(-1)


@dataclass(frozen=True)
class AttractorEnergy:
    """‖x − x*‖² / (2σ_S²) on the end effector, summed over all waypoints, over the first k, or on
    the last one."""

    target: Sequence[float] | Tensor  # x*, world frame, (3,) or (B, 3)
    sigma: float = 0.1  # σ_S, metres
    waypoints: Waypoints = "all"

    def __post_init__(self) -> None:
        if not self.sigma > 0:
            raise ValueError(f"AttractorEnergy.sigma must be > 0 metres, got {self.sigma}")
        check_waypoints(self.waypoints, "AttractorEnergy.waypoints")

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        offset = trajectory.ee_pos - target_tensor(self.target, trajectory.ee_pos)
        per_waypoint = (offset * offset).sum(-1) / (2.0 * self.sigma**2)
        return select_waypoints(per_waypoint, self.waypoints)


@dataclass(frozen=True)
class AttractorTerm:
    """The attractor's entry in a guidance config (kind "attractor")."""

    target: Vec3
    name: Text = "attractor"
    weight: NonNegative = 5.0
    sigma: Positive = 0.1
    waypoints: WaypointsField = "all"
    kind: Literal["attractor"] = "attractor"


def build_attractor(term: AttractorTerm, inputs: BuildInputs) -> AttractorEnergy:
    return AttractorEnergy(term.target, term.sigma, term.waypoints)
