"""Energy terms: small typed callables RobotTrajectory -> (B,) energies, one job each."""

from energies.terms.attractor import AttractorEnergy, Waypoints
from energies.terms.collision import (
    GROUP_NAMES,
    SPHERE_GROUPS,
    CollisionEnergy,
    GroupBarrier,
    PlaneField,
    per_sphere,
)
from energies.terms.demo_path import DemoPathEnergy, advance_progress, monotonic_alignment
from energies.terms.orientation import ApproachOrientationEnergy

__all__ = [
    "ApproachOrientationEnergy",
    "AttractorEnergy",
    "GROUP_NAMES",
    "SPHERE_GROUPS",
    "CollisionEnergy",
    "GroupBarrier",
    "PlaneField",
    "per_sphere",
    "DemoPathEnergy",
    "Waypoints",
    "advance_progress",
    "monotonic_alignment",
]
