"""Approach orientation: turns the gripper's approach axis towards the attractor."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch
from torch import Tensor

from energies.terms.attractor import Waypoints, WaypointsField, select_waypoints, target_tensor
from energies.terms.inputs import BuildInputs
from energies.trajectory import RobotTrajectory
from energies.validation import NonNegative, Text, Vec3


@dataclass(frozen=True)
class ApproachOrientationEnergy:
    """1 − r·r* with r = R g (g = [0, 0, 1], the Panda hand's approach axis) and
    r* = (x* − x)/‖x* − x‖, the direction from the end effector to the target.

    ‖x* − x‖ is softened to sqrt(‖x* − x‖² + ε²) so the term stays smooth, and finite, at the target
    (where r* fades to zero and the energy to 1).
    """

    target: Sequence[float] | Tensor
    waypoints: Waypoints = "all"
    approach_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    softening: float = 1e-3  # ε, metres

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        to_target = target_tensor(self.target, trajectory.ee_pos) - trajectory.ee_pos
        length = torch.sqrt((to_target * to_target).sum(-1, keepdim=True) + self.softening**2)
        wanted = to_target / length
        g = torch.as_tensor(self.approach_axis, dtype=wanted.dtype, device=wanted.device)
        approach = trajectory.ee_rot @ g  # (B, H, 3)
        per_waypoint = 1.0 - (approach * wanted).sum(-1)
        return select_waypoints(per_waypoint, self.waypoints)


@dataclass(frozen=True)
class OrientationTerm:
    """The approach orientation's entry in a guidance config (kind "orientation")."""

    target: Vec3
    name: Text = "orientation"
    weight: NonNegative = 0.1
    waypoints: WaypointsField = "last"
    kind: Literal["orientation"] = "orientation"


def build_orientation(term: OrientationTerm, inputs: BuildInputs) -> ApproachOrientationEnergy:
    return ApproachOrientationEnergy(term.target, term.waypoints)
