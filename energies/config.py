"""Guidance configs: one versioned JSON document describing a whole guidance.

    {"format": "omniguide.guidance", "version": 2, "seed": 0,
     "sampler": {"steps": 10, "init_selection": true, "init_candidates": 8, "init_steps": 2,
                 "denoise_guidance": true, "clip": 1.0, "clip_scope": "chunk",
                 "clip_placement": "sum", "jacobian": "identity"},
     "field": {"voxel_size": 0.02, "lower": [x, y, z], "upper": [x, y, z], "gradient": "smooth"},
     "neutral": {"gripper_open": 0.05, "gripper_closed": 0.10, "target_border": 0.05},
     "freeze": {"enter": 0.10, "exit": 0.15} or null,
     "repellers": [{"name": "r1", "centre": [x, y, z], "radius": 0.05}],
     "terms": [{"kind": "collision", "name": "collision", "weight": 0.02, "barrier": 0.15,
                "groups": {"fingers": {"barrier": 0.05, "weight": 1.0}, ...}},
               {"kind": "support", "name": "support", "weight": 1.0, "height": null,
                "barrier": 0.05, "groups": {...}},
               {"kind": "attractor", "name": "target", "weight": 5.0, "target": [x, y, z],
                "sigma": 0.1, "waypoints": "all" | "last" | k},
               {"kind": "orientation", "name": "approach", "weight": 0.1, "target": [x, y, z],
                "waypoints": "last"},
               {"kind": "demo_path", "name": "demo", "weight": 1.0, "sigma": 0.05, "progress": 0,
                "path": [[x, y, z], ...], "timestamps": [t, ...] or null,
                "window": metres or null, "alignment": "paper"}]}

Collision and support groups (fingers, hand, wrist, arm; see energies.terms.SPHERE_GROUPS) give a
sphere group its own barrier distance and weight; a group left out keeps the term's barrier and
weight 1. The support term is the table top as a plane of its own (height null: the scene's,
filled in by whoever knows it), so the scene cloud can leave the table out and the fingers still
keep off it with a small barrier. `neutral` and `freeze` are read by the closed-loop planner, not
by the energies: cloud points within `gripper_open` (gripper open) or `gripper_closed` metres of
the end effector, or within `target_border` of the target's box, do not repel; guidance stops once
the end effector is within `freeze.enter` of the target and starts again beyond `freeze.exit`.

Version 1 documents (clip_mode "norm" | "value") are read as clip_scope "chunk" | "entry" with
placement "sum"; they have no neutral zone and no freeze zone, so they guide as they did.

Loading validates every field and names the bad one with the expected form; saving is atomic and
refuses to replace an existing file unless told to; load(save(c)) == c exactly.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

import numpy as np
import torch

from energies.field import DistanceField, SphereRepeller, UnionField, VoxelDistanceField
from energies.files import write_atomically
from energies.guidance import Guidance, Term
from energies.robot import read_collision_spheres
from energies.sampler import CLIP_PLACEMENTS, CLIP_SCOPES, SamplerSettings
from energies.terms import (
    GROUP_NAMES,
    ApproachOrientationEnergy,
    AttractorEnergy,
    CollisionEnergy,
    DemoPathEnergy,
    GroupBarrier,
    PlaneField,
    per_sphere,
)
from energies.terms.attractor import Waypoints
from energies.terms.demo_path import ALIGNMENTS, Alignment
from energies.validation import ConfigError as ConfigError  # re-exported: what load raises
from energies.validation import JsonReader, Vec3, read_json_file

FORMAT = "omniguide.guidance"
VERSION = 2
READABLE_VERSIONS = (1, 2)


@dataclass(frozen=True)
class FieldConfig:
    voxel_size: float = 0.02
    lower: Vec3 = (-0.6, -0.6, 0.0)
    upper: Vec3 = (0.6, 0.6, 1.0)
    gradient: Literal["smooth", "exact"] = "smooth"


@dataclass(frozen=True)
class NeutralConfig:
    """Cloud points that never repel (metres); 0 turns a zone off."""

    gripper_open: float = 0.0  # around the end effector while the gripper is open
    gripper_closed: float = 0.0  # ... and while it is closed (holding)
    target_border: float = 0.0  # around the perceived target's box


@dataclass(frozen=True)
class FreezeConfig:
    """Guidance off within `enter` metres of the target, on again beyond `exit` (hysteresis)."""

    enter: float = 0.10
    exit: float = 0.15


@dataclass(frozen=True)
class GroupConfig:
    name: str  # one of energies.terms.GROUP_NAMES
    barrier: float
    weight: float = 1.0


@dataclass(frozen=True)
class RepellerConfig:
    name: str
    centre: Vec3
    radius: float


@dataclass(frozen=True)
class CollisionTerm:
    name: str = "collision"
    weight: float = 0.02
    barrier: float = 0.15
    groups: tuple[GroupConfig, ...] = ()
    kind: Literal["collision"] = "collision"


@dataclass(frozen=True)
class SupportTerm:
    name: str = "support"
    weight: float = 1.0
    height: float | None = None  # the support plane's z; None: the scene's table top
    barrier: float = 0.05
    groups: tuple[GroupConfig, ...] = ()
    kind: Literal["support"] = "support"


@dataclass(frozen=True)
class AttractorTerm:
    target: Vec3
    name: str = "attractor"
    weight: float = 5.0
    sigma: float = 0.1
    waypoints: Waypoints = "all"
    kind: Literal["attractor"] = "attractor"


@dataclass(frozen=True)
class OrientationTerm:
    target: Vec3
    name: str = "orientation"
    weight: float = 0.1
    waypoints: Waypoints = "last"
    kind: Literal["orientation"] = "orientation"


@dataclass(frozen=True)
class DemoPathTerm:
    path: tuple[Vec3, ...]
    name: str = "demo"
    weight: float = 1.0
    sigma: float = 0.05
    progress: int = 0
    timestamps: tuple[float, ...] | None = None
    window: float | None = None  # metres; see DemoPathEnergy
    alignment: Alignment = "paper"
    kind: Literal["demo_path"] = "demo_path"


TermConfig = CollisionTerm | SupportTerm | AttractorTerm | OrientationTerm | DemoPathTerm
TERM_KINDS = ("collision", "support", "attractor", "orientation", "demo_path")


@dataclass(frozen=True)
class GuidanceConfig:
    terms: tuple[TermConfig, ...] = ()
    sampler: SamplerSettings = field(default_factory=SamplerSettings)
    field: FieldConfig = field(default_factory=FieldConfig)
    repellers: tuple[RepellerConfig, ...] = ()
    seed: int = 0
    neutral: NeutralConfig = NeutralConfig()
    freeze: FreezeConfig | None = None

    def to_json(self) -> dict[str, Any]:
        def term_dict(t: TermConfig) -> dict[str, Any]:
            d = asdict(t)
            if isinstance(t, (CollisionTerm, SupportTerm)):
                d["groups"] = {g.name: {"barrier": g.barrier, "weight": g.weight} for g in t.groups}
            if isinstance(t, DemoPathTerm):
                d["path"] = [list(p) for p in t.path]
                d["timestamps"] = None if t.timestamps is None else list(t.timestamps)
            return {k: (list(v) if isinstance(v, tuple) else v) for k, v in d.items()}

        return {
            "format": FORMAT,
            "version": VERSION,
            "seed": self.seed,
            "sampler": asdict(self.sampler),
            "field": {
                k: (list(v) if isinstance(v, tuple) else v) for k, v in asdict(self.field).items()
            },
            "neutral": asdict(self.neutral),
            "freeze": None if self.freeze is None else asdict(self.freeze),
            "repellers": [
                {"name": r.name, "centre": list(r.centre), "radius": r.radius}
                for r in self.repellers
            ],
            "terms": [term_dict(t) for t in self.terms],
        }


def _read_groups(r: JsonReader) -> tuple[GroupConfig, ...]:
    raw = r.raw("groups", {})
    where = f"{r.where}.groups"
    if not isinstance(raw, dict):
        r.fail(where, f"must be an object keyed by sphere group ({', '.join(GROUP_NAMES)})", raw)
    groups = []
    for name, value in raw.items():
        if name not in GROUP_NAMES:
            r.fail(
                f"{where}.{name}",
                f"must be a sphere group, one of {{{', '.join(GROUP_NAMES)}}}",
                name,
            )
        g = JsonReader(value, f"{where}.{name}", r.source)
        g.unknown({"barrier", "weight"})
        groups.append(
            GroupConfig(
                name, g.number("barrier", positive=True), g.number("weight", 1.0, minimum=0.0)
            )
        )
    return tuple(groups)


def _read_waypoints(r: JsonReader, default: str) -> Waypoints:
    value = r.raw("waypoints", default)
    if value in ("all", "last"):
        return value
    if isinstance(value, int) and not isinstance(value, bool) and value >= 1:
        return value
    r.fail(
        f"{r.where}.waypoints", 'must be "all", "last" or an integer k >= 1 (the first k)', value
    )
    raise AssertionError  # fail raises


def _read_term(r: JsonReader) -> TermConfig:
    kind = r.choice("kind", TERM_KINDS)
    common = {"name": r.text("name", kind), "weight": r.number("weight", minimum=0.0)}
    if kind == "collision":
        r.unknown({"kind", "name", "weight", "barrier", "groups"})
        return CollisionTerm(
            barrier=r.number("barrier", 0.15, positive=True), groups=_read_groups(r), **common
        )
    if kind == "support":
        r.unknown({"kind", "name", "weight", "height", "barrier", "groups"})
        height = r.raw("height", None)
        return SupportTerm(
            height=None if height is None else r.number("height"),
            barrier=r.number("barrier", 0.05, positive=True),
            groups=_read_groups(r),
            **common,
        )
    if kind in ("attractor", "orientation"):
        waypoints = _read_waypoints(r, "all" if kind == "attractor" else "last")
        if kind == "attractor":
            r.unknown({"kind", "name", "weight", "target", "sigma", "waypoints"})
            return AttractorTerm(
                target=r.vec3("target"),
                sigma=r.number("sigma", 0.1, positive=True),
                waypoints=waypoints,
                **common,
            )
        r.unknown({"kind", "name", "weight", "target", "waypoints"})
        return OrientationTerm(target=r.vec3("target"), waypoints=waypoints, **common)
    r.unknown(
        {"kind", "name", "weight", "path", "sigma", "progress", "timestamps", "window", "alignment"}
    )
    raw_path = r.raw("path")
    if not isinstance(raw_path, list) or len(raw_path) == 0:
        r.fail(f"{r.where}.path", "must be a non-empty list of [x, y, z] points", raw_path)
    path = tuple(r.vec3("", value=p, where=f"{r.where}.path[{i}]") for i, p in enumerate(raw_path))
    stamps = r.raw("timestamps", None)
    if stamps is not None:
        ok = (
            isinstance(stamps, list)
            and len(stamps) == len(path)
            and all(
                isinstance(t, (int, float)) and not isinstance(t, bool) and math.isfinite(t)
                for t in stamps
            )
        )
        if ok and any(b < a for a, b in zip(stamps, stamps[1:], strict=False)):
            ok = False
        if not ok:
            r.fail(
                f"{r.where}.timestamps",
                f"must be null or {len(path)} non-decreasing seconds",
                stamps,
            )
        stamps = tuple(float(t) for t in stamps)
    progress = r.integer("progress", 0)
    if progress > len(path):
        r.fail(f"{r.where}.progress", f"must be at most the path length {len(path)}", progress)
    window = r.raw("window", None)
    if window is not None:
        window = r.number("window", positive=True)
    return DemoPathTerm(
        path=path,
        sigma=r.number("sigma", 0.05, positive=True),
        progress=progress,
        timestamps=stamps,
        window=window,
        alignment=r.choice("alignment", ALIGNMENTS, "paper"),
        **common,
    )


def from_json(data: Any, source: str = "<guidance config>") -> GuidanceConfig:
    """Validates a parsed JSON document; `source` (a file name) prefixes every error."""
    top = JsonReader(data, "", source)
    if top.raw("format", None) != FORMAT:
        top.fail("format", f"must be {FORMAT!r}", top.raw("format", None))
    version = top.raw("version", None)
    if (
        not isinstance(version, int)
        or isinstance(version, bool)
        or version not in READABLE_VERSIONS
    ):
        top.fail("version", f"this build reads versions {list(READABLE_VERSIONS)}", version)
    known = {"format", "version", "seed", "sampler", "field", "repellers", "terms"}
    top.unknown(known if version == 1 else known | {"neutral", "freeze"})
    s = JsonReader(top.raw("sampler", {}), "sampler", source)
    defaults = SamplerSettings()
    if version == 1:  # clip_mode norm | value became clip_scope chunk | entry, placement sum
        s.unknown(
            {f for f in SamplerSettings.__dataclass_fields__} - {"clip_scope", "clip_placement"}
            | {"clip_mode"}
        )
        mode = s.choice("clip_mode", ("norm", "value"), "norm")
        scope, placement = ("chunk" if mode == "norm" else "entry"), "sum"
    else:
        s.unknown({f for f in SamplerSettings.__dataclass_fields__})
        scope = s.choice("clip_scope", CLIP_SCOPES, defaults.clip_scope)
        placement = s.choice("clip_placement", CLIP_PLACEMENTS, defaults.clip_placement)
    sampler = SamplerSettings(
        steps=s.integer("steps", defaults.steps, minimum=1),
        init_selection=s.boolean("init_selection", defaults.init_selection),
        init_candidates=s.integer("init_candidates", defaults.init_candidates, minimum=1),
        init_steps=s.integer("init_steps", defaults.init_steps, minimum=1),
        denoise_guidance=s.boolean("denoise_guidance", defaults.denoise_guidance),
        clip=s.number("clip", defaults.clip, positive=True),
        clip_scope=scope,
        clip_placement=placement,
        jacobian=s.choice("jacobian", ("identity", "policy"), defaults.jacobian),
    )
    f = JsonReader(top.raw("field", {}), "field", source)
    f.unknown({"voxel_size", "lower", "upper", "gradient"})
    fd = FieldConfig()
    field_config = FieldConfig(
        voxel_size=f.number("voxel_size", fd.voxel_size, positive=True),
        lower=f.vec3("lower", list(fd.lower)),
        upper=f.vec3("upper", list(fd.upper)),
        gradient=f.choice("gradient", ("smooth", "exact"), fd.gradient),
    )
    if not all(u > lo for lo, u in zip(field_config.lower, field_config.upper, strict=True)):
        f.fail(
            "field.upper",
            f"must exceed field.lower {list(field_config.lower)} on every axis",
            list(field_config.upper),
        )
    repellers: list[RepellerConfig] = []
    for r in top.objects("repellers"):
        r.unknown({"name", "centre", "radius"})
        if r.text("name") in [known.name for known in repellers]:
            r.fail(f"{r.where}.name", "must be unique among the repellers", r.text("name"))
        repellers.append(
            RepellerConfig(r.text("name"), r.vec3("centre"), r.number("radius", minimum=0.0))
        )
    terms = tuple(_read_term(t) for t in top.objects("terms"))
    names = [t.name for t in terms]
    for i, name in enumerate(names):
        if name in names[:i]:
            top.fail(f"terms[{i}].name", "must be unique among the terms", name)
    return GuidanceConfig(
        terms=terms,
        sampler=sampler,
        field=field_config,
        repellers=tuple(repellers),
        seed=top.integer("seed", 0),
        neutral=_read_neutral(top),
        freeze=_read_freeze(top),
    )


def _read_neutral(top: JsonReader) -> NeutralConfig:
    n = JsonReader(top.raw("neutral", {}), "neutral", top.source)
    n.unknown(set(NeutralConfig.__dataclass_fields__))
    return NeutralConfig(
        **{k: n.number(k, 0.0, minimum=0.0) for k in NeutralConfig.__dataclass_fields__}
    )


def _read_freeze(top: JsonReader) -> FreezeConfig | None:
    raw = top.raw("freeze", None)
    if raw is None:
        return None
    f = JsonReader(raw, "freeze", top.source)
    f.unknown({"enter", "exit"})
    enter = f.number("enter", positive=True)
    leave = f.number("exit", positive=True)
    if leave < enter:
        f.fail("freeze.exit", f"must be >= freeze.enter ({enter})", leave)
    return FreezeConfig(enter, leave)


def load(path: str | os.PathLike[str]) -> GuidanceConfig:
    return from_json(read_json_file(path), str(path))


def save(config: GuidanceConfig, path: str | os.PathLike[str], overwrite: bool = False) -> None:
    """Writes `config` atomically; a config that `load` would refuse (a NaN weight, say) raises
    the same ConfigError, naming the file and the field, and nothing is written."""
    document = config.to_json()
    from_json(document, str(path))
    write_atomically(path, json.dumps(document, indent=2) + "\n", overwrite)


def build_field(
    config: GuidanceConfig,
    cloud: np.ndarray | torch.Tensor | None,
    dtype: torch.dtype = torch.float32,
    device: torch.device | str = "cpu",
) -> UnionField:
    """The scene's voxel field (if a cloud is given) joined with the config's repellers."""
    fields: list[DistanceField] = []
    if cloud is not None:
        fc = config.field
        fields.append(
            VoxelDistanceField.from_points(
                cloud, fc.lower, fc.upper, fc.voxel_size, fc.gradient, dtype, device
            )
        )
    fields.extend(SphereRepeller(r.centre, r.radius) for r in config.repellers)
    return UnionField(tuple(fields))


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


def build_guidance(
    config: GuidanceConfig,
    field: DistanceField,
    support_height: float | None = None,
    sphere_links: tuple[str, ...] | None = None,
) -> Guidance:
    """The Guidance the sampler runs, with `field` (see build_field) behind the collision terms.

    support_height: the table top's z for a support term whose height is null. sphere_links: the
    link of each sphere the decoder makes (default the Panda's 61), for per-group barriers."""
    terms: list[Term] = []
    for t in config.terms:
        if isinstance(t, CollisionTerm):
            energy: Any = _barrier(t, field, sphere_links)
        elif isinstance(t, SupportTerm):
            height = t.height if t.height is not None else support_height
            if height is None:
                raise ValueError(
                    f"support term {t.name!r} has height null and no support_height was given"
                )
            energy = _barrier(t, PlaneField(height), sphere_links)
        elif isinstance(t, AttractorTerm):
            energy = AttractorEnergy(t.target, t.sigma, t.waypoints)
        elif isinstance(t, OrientationTerm):
            energy = ApproachOrientationEnergy(t.target, t.waypoints)
        else:
            path = torch.tensor(t.path, dtype=torch.float64)
            energy = DemoPathEnergy(path, t.sigma, t.progress, t.window, t.alignment)
        terms.append(Term(t.name, t.weight, energy))
    return Guidance(terms)
