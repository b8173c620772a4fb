"""Guidance configs: one versioned JSON document describing a whole guidance.

    {"format": "omniguide.guidance", "version": 2, "seed": 0,
     "sampler": {"steps": 10, "init_selection": true, "init_candidates": 8, "init_steps": 2,
                 "denoise_guidance": true, "clip": 1.0, "clip_scope": "chunk",
                 "clip_placement": "sum", "jacobian": "identity", "init_lookahead": false,
                 "score_only": []},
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

A term's "kind" is any kind registered in energies.terms.registry (the five above ship); each
kind's entry schema lives in its term's file, and build_guidance builds it through the registry.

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
`sampler.init_lookahead` (energies.sampler.SamplerSettings) may be left out of a version 2
document: it reads as false, the paper's selection every earlier document meant. So may
`sampler.score_only` (the term kinds that score the initial noise and the look-ahead but do not
bend the denoising): it reads as [], every term steering.

A version 2 document may name another config it extends ("extends": "semantic.json", beside
it) and write only what differs; energies/config_extends.py says how the two merge.

Loading validates every field and names the bad one with the expected form; saving is atomic and
refuses to replace an existing file unless told to; load(save(c)) == c exactly.
"""

from __future__ import annotations

import functools
import json
import operator
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal

import numpy as np
import torch

from energies.config_extends import EXTENDS, resolve
from energies.field import DistanceField, SphereRepeller, UnionField, VoxelDistanceField
from energies.files import write_atomically
from energies.guidance import Guidance, Term
from energies.sampler import SamplerSettings
from energies.terms import registry

# The built-in kinds' entries, re-exported: a config's readers name them from here.
from energies.terms.attractor import AttractorTerm as AttractorTerm  # noqa: I001
from energies.terms.attractor import WaypointsField as WaypointsField
from energies.terms.collision import CollisionTerm as CollisionTerm
from energies.terms.collision import GroupConfig as GroupConfig
from energies.terms.collision import Groups as Groups
from energies.terms.collision import SupportTerm as SupportTerm
from energies.terms.collision import panda_sphere_links as panda_sphere_links
from energies.terms.demo_path import DemoPathTerm as DemoPathTerm
from energies.terms.inputs import BuildInputs
from energies.terms.orientation import OrientationTerm as OrientationTerm
from energies.terms.registry import TermSchema
from energies.validation import (
    AtLeastOne,
    Count,
    FieldError,
    NonNegative,
    Positive,
    ReadAs,
    Tagged,
    Text,
    Vec3,
    dump,
    envelope,
    fields_of,
    forget_schemas,
    read,
    read_envelope,
    read_json_file,
    strict_copy,
)
from energies.validation import ConfigError as ConfigError  # re-exported: what load raises

FORMAT = "omniguide.guidance"
VERSION = 2
READABLE_VERSIONS = (1, 2)

# The file's schema is the dataclasses below: their annotations are what `load` checks, their
# check() methods what a type cannot say; `to_json` writes through the same annotations.

# SamplerSettings (energies.sampler) knows nothing of files: it reads with its own fields and
# defaults, strictly typed, and these ranges (those its __post_init__ enforces).
SamplerFile = strict_copy(
    SamplerSettings,
    "SamplerFile",
    steps=AtLeastOne,
    init_candidates=AtLeastOne,
    init_steps=AtLeastOne,
    clip=Positive,
)


@dataclass(frozen=True)
class FieldConfig:
    voxel_size: Positive = 0.02
    lower: Vec3 = (-0.6, -0.6, 0.0)
    upper: Vec3 = (0.6, 0.6, 1.0)
    gradient: Literal["smooth", "exact"] = "smooth"

    def check(self) -> None:
        if not all(u > lo for lo, u in zip(self.lower, self.upper, strict=True)):
            where = f"must exceed field.lower {list(self.lower)} on every axis"
            raise FieldError("upper", where, list(self.upper))


@dataclass(frozen=True)
class NeutralConfig:
    """Cloud points that never repel (metres); 0 turns a zone off."""

    gripper_open: NonNegative = 0.0  # around the end effector while the gripper is open
    gripper_closed: NonNegative = 0.0  # ... and while it is closed (holding)
    target_border: NonNegative = 0.0  # around the perceived target's box


@dataclass(frozen=True)
class FreezeConfig:
    """Guidance off within `enter` metres of the target, on again beyond `exit` (hysteresis)."""

    enter: Positive = 0.10
    exit: Positive = 0.15

    def check(self) -> None:
        if self.exit < self.enter:
            raise FieldError("exit", f"must be >= freeze.enter ({self.enter})", self.exit)


@dataclass(frozen=True)
class RepellerConfig:
    name: Text
    centre: Vec3
    radius: NonNegative


# The terms' entries are the registered kinds' schemas (energies.terms.registry): the union is
# remade whenever a kind is registered or unregistered, so a file may name any registered kind.
# Static checkers see the entries' common protocol.
def _term_union() -> Any:
    return functools.reduce(operator.or_, (k.schema for k in registry.kinds()))


if TYPE_CHECKING:
    TermConfig = TermSchema
else:
    TermConfig = _term_union()


def _remake_term_union() -> None:
    globals()["TermConfig"] = _term_union()
    forget_schemas()


registry.on_change(_remake_term_union)


def term_kinds() -> tuple[str, ...]:
    """The kinds a config may name now (the built-in ones and any registered since)."""
    return registry.names()


@dataclass(frozen=True)
class GuidanceConfig:
    terms: tuple[Annotated[TermConfig, Tagged], ...] = ()
    sampler: Annotated[SamplerSettings, ReadAs(SamplerFile)] = field(
        default_factory=SamplerSettings
    )
    field: FieldConfig = field(default_factory=FieldConfig)
    repellers: tuple[RepellerConfig, ...] = ()
    seed: Count = 0
    neutral: NeutralConfig = NeutralConfig()
    freeze: FreezeConfig | None = None

    def check(self) -> None:
        for what, items in (("terms", self.terms), ("repellers", self.repellers)):
            names = [item.name for item in items]
            for i, name in enumerate(names):
                if name in names[:i]:
                    raise FieldError(f"{what}[{i}].name", f"must be unique among the {what}", name)
        kinds = term_kinds()
        for i, kind in enumerate(self.sampler.score_only):
            if kind not in kinds:
                raise FieldError(f"sampler.score_only[{i}]", f"must be a term kind {kinds}", kind)

    def to_json(self) -> dict[str, Any]:
        return envelope(FORMAT, VERSION, dump(GuidanceConfig, self))


_V2_ONLY = {
    "": ("neutral", "freeze"),
    "sampler": ("clip_scope", "clip_placement", "init_lookahead", "score_only"),
}


def _upgrade_version_1(body: dict[str, Any], source: str) -> dict[str, Any]:
    """A version 1 document as version 2: clip_mode norm | value is clip_scope chunk | entry
    with placement sum; v1 has no neutral or freeze zone (nor their keys)."""
    sampler = body.get("sampler", {})
    for where, node, schema in (("", body, GuidanceConfig), ("sampler", sampler, SamplerFile)):
        if not isinstance(node, dict):
            continue  # the version 2 schema names what is wrong
        known = set(fields_of(schema)) - set(_V2_ONLY[where])
        known |= {"clip_mode"} if where else {"format", "version"}
        for key in node:
            if key not in known:
                at = f"{where}.{key}" if where else key
                listed = ", ".join(sorted(known))
                raise ConfigError(
                    f"{source}: {at}: is not a known field (known: {listed}), got {node[key]!r}"
                )
    if not isinstance(sampler, dict):
        return body
    sampler = dict(sampler)
    mode = sampler.pop("clip_mode", "norm")
    if mode not in ("norm", "value"):
        raise ConfigError(
            f"{source}: sampler.clip_mode: must be one of {{norm, value}}, got {mode!r}"
        )
    sampler |= {"clip_scope": "chunk" if mode == "norm" else "entry", "clip_placement": "sum"}
    return {**body, "sampler": sampler}


def from_json(
    data: Any,
    source: str = "<guidance config>",
    folder: str | os.PathLike[str] | None = None,
    _chain: tuple[Path, ...] = (),
) -> GuidanceConfig:
    """Validates a parsed JSON document; `source` (a file name) prefixes every error. A version 2
    document may extend another config (energies.config_extends), found in `folder`."""
    version, body = read_envelope(data, source, FORMAT, READABLE_VERSIONS)
    if version == 1:
        body = _upgrade_version_1(body, source)
    elif EXTENDS in body:
        where = None if folder is None else Path(folder)
        body = resolve(body, source, where, _chain, _whole_body)
    return read(GuidanceConfig, body, source, also_known=("format", "version"))


def _whole_body(path: Path, chain: tuple[Path, ...]) -> dict[str, Any]:
    """The config at `path` read and validated (its own bases too), written out whole."""
    config = from_json(read_json_file(path), str(path), path.parent, chain)
    return {k: v for k, v in config.to_json().items() if k not in ("format", "version")}


def load(path: str | os.PathLike[str]) -> GuidanceConfig:
    where = Path(path)
    return from_json(read_json_file(path), str(path), where.parent, (where.resolve(),))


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
    voxel_field: Callable[..., VoxelDistanceField] = VoxelDistanceField.from_points,
) -> UnionField:
    """The scene's voxel field (if a cloud is given) joined with the config's repellers.

    voxel_field(cloud, lower, upper, voxel_size, gradient, dtype, device) makes the voxel field:
    by default a fresh build (energies.field_cache.FieldCache.field passes its reuse)."""
    fields: list[DistanceField] = []
    if cloud is not None:
        fc = config.field
        fields.append(
            voxel_field(cloud, fc.lower, fc.upper, fc.voxel_size, fc.gradient, dtype, device)
        )
    fields.extend(SphereRepeller(r.centre, r.radius) for r in config.repellers)
    return UnionField(tuple(fields))


def build_guidance(
    config: GuidanceConfig,
    field: DistanceField,
    support_height: float | None = None,
    sphere_links: tuple[str, ...] | None = None,
) -> Guidance:
    """The Guidance the sampler runs, with `field` (see build_field) behind the collision terms.

    support_height: the table top's z for a support term whose height is null. sphere_links: the
    link of each sphere the decoder makes (default the Panda's 61), for per-group barriers."""
    inputs = BuildInputs(field, support_height, sphere_links)
    terms = [Term(t.name, t.weight, registry.kind_of(t).build(t, inputs)) for t in config.terms]
    return Guidance(terms)
