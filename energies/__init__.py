"""energies: test-time guidance fields for flow-matching robot policies (the OmniGuide method).

torch + numpy/scipy + pytorch-kinematics + pydantic (the file formats' schemas) only; nothing here
imports the studio, viser or pybullet.
"""

from energies.config import (
    ConfigError,
    GuidanceConfig,
    build_field,
    build_guidance,
    from_json,
    load,
    save,
)
from energies.decoders import JointPositionDecoder, RelativeEEDecoder, Unnormalizer
from energies.field import SphereRepeller, UnionField, VoxelDistanceField
from energies.guidance import Guidance, GuidanceValue, Term
from energies.policy import FlowPolicy, PolicySpec, ReversedTimePolicy
from energies.robot import Panda
from energies.sampler import SampleResult, SamplerSettings, StepTrace, sample
from energies.terms import (
    ApproachOrientationEnergy,
    AttractorEnergy,
    CollisionEnergy,
    DemoPathEnergy,
    advance_progress,
    monotonic_alignment,
)
from energies.trajectory import RobotTrajectory

__all__ = [
    "ApproachOrientationEnergy",
    "AttractorEnergy",
    "CollisionEnergy",
    "ConfigError",
    "DemoPathEnergy",
    "FlowPolicy",
    "Guidance",
    "GuidanceConfig",
    "GuidanceValue",
    "JointPositionDecoder",
    "Panda",
    "PolicySpec",
    "RelativeEEDecoder",
    "ReversedTimePolicy",
    "RobotTrajectory",
    "SampleResult",
    "SamplerSettings",
    "SphereRepeller",
    "StepTrace",
    "Term",
    "UnionField",
    "Unnormalizer",
    "VoxelDistanceField",
    "advance_progress",
    "build_field",
    "build_guidance",
    "from_json",
    "load",
    "monotonic_alignment",
    "sample",
    "save",
]
