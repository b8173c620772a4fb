"""The studio's session: every field, path and slider, as one value that saves and restores.

The guidance part is the core's versioned guidance config (what Export downloads and what
`omniguide eval --guidance` runs); the session file adds what a config does not hold: the scene
and its seed, the policy chosen (a shipped checkpoint's file name or another checkpoint's path),
every recorded wrist path (the config holds only the active one), the objects
marked task-relevant, the number of samples drawn and the rollout's re-plans.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Annotated, Any

from annotated_types import MinLen
from pydantic import Strict

from energies.config import (
    AttractorTerm,
    CollisionTerm,
    DemoPathTerm,
    FieldConfig,
    FreezeConfig,
    GroupConfig,
    GuidanceConfig,
    NeutralConfig,
    OrientationTerm,
    RepellerConfig,
    SupportTerm,
    TermConfig,
    WaypointsField,
    from_json,
)
from energies.files import write_atomically
from energies.sampler import SamplerSettings
from energies.validation import (
    AtLeastOne,
    ConfigError,
    Count,
    FieldError,
    Form,
    Number,
    Text,
    Vec3,
    dump,
    envelope,
    read,
    read_envelope,
    read_json_file,
)
from studio.app.ranges import FIELD_SIZE, KNOB_RANGES, ROLLOUT, SAMPLES, Range
from studio.configs import shipped_config

log = logging.getLogger(__name__)

# The table top and the neutral zones as eval's collision config has them: a plane with a small
# barrier for the fingers, no repulsion around the hand and within 5 cm of a target.
_EVAL = shipped_config("collision.json")
DEFAULT_SUPPORT = tuple(t for t in _EVAL.terms if isinstance(t, SupportTerm))
DEFAULT_NEUTRAL = _EVAL.neutral

# The term kinds the studio's sliders and gizmos edit. A config's terms of any other kind (the
# support plane, a kind registered in energies.terms.registry) are kept as they came and written
# back unchanged: the rollout runs them as eval does, and a new kind needs nothing here.
EDITED_KINDS = ("collision", "attractor", "orientation", "demo_path")

SESSION_FORMAT = "omniguide.studio_session"
SESSION_VERSION = 1


def _orientation_owners(
    attractors: Sequence[AttractorTerm], orientation: Sequence[OrientationTerm], source: str
) -> dict[str, OrientationTerm]:
    """attractor name -> its orientation term. The studio turns the approach towards an
    attractor, so each orientation term belongs to an attractor at its target: the one it is
    named after ("NAME:orientation", as the studio writes it) if several are there."""
    owners: dict[str, OrientationTerm] = {}
    for term in orientation:
        named = term.name.removesuffix(":orientation")
        there = [a for a in attractors if a.name not in owners and a.target == term.target]
        if not there:
            raise ConfigError(
                f"{source}: terms: orientation term {term.name!r} has no attractor at its target "
                f"{list(term.target)}; the studio turns the approach towards an attractor"
            )
        owner = next((a for a in there if a.name == named), there[0])
        owners[owner.name] = term
    return owners


@dataclass(frozen=True)
class Attractor:
    name: str
    position: Vec3
    sigma: float = 0.1
    orientation: bool = False  # also pull the approach direction towards it
    waypoints: WaypointsField = "all"  # the waypoints it pulls (energies.config.AttractorTerm)
    orientation_waypoints: WaypointsField = "last"  # and those the orientation term turns


@dataclass(frozen=True)
class Knobs:
    """The sliders and switches."""

    collision_weight: float = 1.0
    barrier: float = 0.15
    attractor_weight: float = 5.0
    orientation_weight: float = 0.1
    demo_weight: float = 0.3
    sigma_h: float = 0.05
    clip: float = 10.0
    steps: int = 10
    candidates: int = 8
    seed: int = 0
    init_selection: bool = True
    denoise_guidance: bool = True
    through_policy: bool = False


@dataclass(frozen=True)
class WristTrack:
    positions: Annotated[tuple[Vec3, ...], MinLen(2), Form("a list of at least 2 [x, y, z] points")]
    timestamps: tuple[Number, ...] | None = None

    def check(self) -> None:
        n = len(self.positions)
        if self.timestamps is not None and len(self.timestamps) != n:
            expected = f"must be a list of {n} finite numbers (one per position)"
            raise FieldError("timestamps", expected, list(self.timestamps))


@dataclass(frozen=True)
class Session:
    scene: str = "tabletop"
    scene_seed: int = 0
    attractors: tuple[Attractor, ...] = ()
    repellers: tuple[RepellerConfig, ...] = ()
    paths: dict[str, WristTrack] = field(default_factory=dict)
    active_path: str | None = None
    knobs: Knobs = Knobs()
    task_relevant: tuple[str, ...] = ()  # objects whose points leave the collision field
    samples: int = 4
    rollout_chunks: int = int(ROLLOUT.high)  # re-plans per rollout: the longest episode's
    # the policy chosen: a shipped checkpoint's file name or another checkpoint file's path;
    # None: the one the studio was started with (the bundled one without --policy)
    policy: str | None = None
    field: FieldConfig = FieldConfig(
        voxel_size=0.02, lower=(-0.2, -0.7, 0.0), upper=(1.1, 0.7, 0.9)
    )
    # What an imported config holds that no slider edits; kept so the rollout runs it as eval does.
    collision_groups: tuple[GroupConfig, ...] = ()  # per link group barriers and weights
    # the terms of kinds not in EDITED_KINDS, kept as imported; by default eval's support plane
    # (height null: the table top), as the field leaves the table out
    other_terms: tuple[TermConfig, ...] = DEFAULT_SUPPORT
    neutral: NeutralConfig = DEFAULT_NEUTRAL
    freeze: FreezeConfig | None = None
    # init_steps, clip scope and placement (the knobs own steps, candidates and the clip: the
    # default copies the knob's clip so that a saved and reloaded default session is unchanged)
    sampler: SamplerSettings = SamplerSettings(clip=Knobs().clip)

    def guidance_config(self) -> GuidanceConfig:
        k = self.knobs
        terms: list[Any] = [
            CollisionTerm(
                weight=k.collision_weight, barrier=k.barrier, groups=self.collision_groups
            )
        ]
        terms.extend(self.other_terms)
        for a in self.attractors:
            terms.append(
                AttractorTerm(
                    a.position,
                    name=a.name,
                    weight=k.attractor_weight,
                    sigma=a.sigma,
                    waypoints=a.waypoints,
                )
            )
            if a.orientation:
                terms.append(
                    OrientationTerm(
                        a.position,
                        name=f"{a.name}:orientation",
                        weight=k.orientation_weight,
                        waypoints=a.orientation_waypoints,
                    )
                )
        track = self.paths.get(self.active_path or "")
        if track is not None:
            terms.append(
                DemoPathTerm(
                    track.positions,
                    name=f"demo:{self.active_path}",
                    weight=k.demo_weight,
                    sigma=k.sigma_h,
                    timestamps=track.timestamps,
                    window=0.05,
                )
            )
        sampler = replace(
            self.sampler,
            steps=k.steps,
            init_selection=k.init_selection,
            init_candidates=k.candidates,
            denoise_guidance=k.denoise_guidance,
            clip=k.clip,
            jacobian="policy" if k.through_policy else "identity",
        )
        return GuidanceConfig(
            tuple(terms), sampler, self.field, self.repellers, k.seed, self.neutral, self.freeze
        )

    def with_config(self, config: GuidanceConfig, source: str = "<config>") -> Session:
        """This session with every field, path and slider of `config` (an import)."""
        collision = [t for t in config.terms if isinstance(t, CollisionTerm)]
        attractors = [t for t in config.terms if isinstance(t, AttractorTerm)]
        orientation = [t for t in config.terms if isinstance(t, OrientationTerm)]
        oriented = _orientation_owners(attractors, orientation, source)
        demos = [t for t in config.terms if isinstance(t, DemoPathTerm)]
        if len(collision) > 1 or len(demos) > 1:
            raise ConfigError(f"{source}: terms: the studio edits one collision and one demo term")
        if len({t.weight for t in attractors}) > 1:
            raise ConfigError(f"{source}: terms: the studio gives all attractors one weight")
        if len({t.weight for t in orientation}) > 1:
            raise ConfigError(f"{source}: terms: the studio gives all orientation terms one weight")
        s = config.sampler
        knobs = Knobs(
            collision_weight=collision[0].weight if collision else 0.0,
            barrier=collision[0].barrier if collision else self.knobs.barrier,
            attractor_weight=attractors[0].weight if attractors else self.knobs.attractor_weight,
            orientation_weight=orientation[0].weight
            if orientation
            else self.knobs.orientation_weight,
            demo_weight=demos[0].weight if demos else self.knobs.demo_weight,
            sigma_h=demos[0].sigma if demos else self.knobs.sigma_h,
            clip=s.clip,
            steps=s.steps,
            candidates=s.init_candidates,
            seed=config.seed,
            init_selection=s.init_selection,
            denoise_guidance=s.denoise_guidance,
            through_policy=s.jacobian == "policy",
        )
        paths = dict(self.paths)
        active = None
        if demos:
            active = demos[0].name.removeprefix("demo:")
            paths[active] = WristTrack(demos[0].path, demos[0].timestamps)
        return replace(
            self,
            attractors=tuple(
                Attractor(
                    t.name,
                    t.target,
                    t.sigma,
                    t.name in oriented,
                    t.waypoints,
                    oriented[t.name].waypoints if t.name in oriented else "last",
                )
                for t in attractors
            ),
            repellers=config.repellers,
            paths=paths,
            active_path=active,
            knobs=knobs,
            field=config.field,
            collision_groups=collision[0].groups if collision else (),
            other_terms=tuple(t for t in config.terms if t.kind not in EDITED_KINDS),
            neutral=config.neutral,
            freeze=config.freeze,
            sampler=config.sampler,
        )

    def to_json(self) -> dict[str, Any]:
        document = SessionFile(
            scene=self.scene,
            scene_seed=self.scene_seed,
            samples=self.samples,
            rollout_chunks=self.rollout_chunks,
            policy=self.policy,
            task_relevant=self.task_relevant,
            paths=self.paths,
            guidance=self.guidance_config().to_json(),
        )
        return envelope(SESSION_FORMAT, SESSION_VERSION, dump(SessionFile, document))


@dataclass(frozen=True, kw_only=True)
class SessionFile:
    """The session file's schema (what follows "format" and "version"): the session's guidance
    config as its own versioned document (energies.config reads it) and what a config lacks."""

    scene: Text
    scene_seed: Count = 0
    samples: AtLeastOne = 4
    rollout_chunks: AtLeastOne = int(ROLLOUT.high)  # (a file from before it: the default)
    # a shipped checkpoint's file name or a checkpoint's path (a file from before it: the default)
    policy: Annotated[Text | None, Form("a checkpoint's file name or path, or null")] = None
    task_relevant: Annotated[
        tuple[Annotated[str, Strict()], ...], Form("a list of object names")
    ] = ()
    paths: Annotated[
        dict[str, WristTrack], Form("an object of name -> {positions, timestamps}")
    ] = field(default_factory=dict)
    guidance: dict[str, Any]  # a guidance config document (energies.config)


def _read_session(data: Any, source: str) -> Session:
    """The session `data` holds, exactly as saved (slider values not clamped)."""
    _, body = read_envelope(data, source, SESSION_FORMAT, (SESSION_VERSION,))
    file = read(SessionFile, body, source, also_known=("format", "version"))
    base = Session(
        scene=file.scene,
        scene_seed=file.scene_seed,
        samples=file.samples,
        rollout_chunks=file.rollout_chunks,
        policy=file.policy,
        task_relevant=file.task_relevant,
        paths=file.paths,
    )
    session = base.with_config(from_json(file.guidance, f"{source}: guidance"), source)
    return replace(session, paths={**file.paths, **session.paths})


def session_from_json(data: Any, source: str) -> Session:
    """The session `data` holds, with slider values outside their ranges clamped (a warning
    each)."""
    session, notes = clamped(_read_session(data, source))
    for note in notes:
        log.warning("%s: %s", source, note)
    return session


def _checked(session: Session) -> list[tuple[str, Range, float]]:
    """(what, its range, its value) for every value of `session` that a slider shows."""
    out: list[tuple[str, Range, float]] = [
        (rng.label, rng, getattr(session.knobs, name)) for name, rng in KNOB_RANGES.items()
    ]
    out.append((SAMPLES.label, SAMPLES, session.samples))
    out.append((ROLLOUT.label, ROLLOUT, session.rollout_chunks))
    out += [(f"{a.name} σ_S", FIELD_SIZE, a.sigma) for a in session.attractors]
    out += [(f"{r.name} radius", FIELD_SIZE, r.radius) for r in session.repellers]
    return out


def range_problems(session: Session) -> list[str]:
    """What in `session` lies outside the studio's slider ranges, one sentence each."""
    return [
        f"{what} = {value:g} is outside the studio's range [{rng.low:g}, {rng.high:g}]"
        for what, rng, value in _checked(session)
        if not rng.contains(value)
    ]


def clamped(session: Session) -> tuple[Session, list[str]]:
    """`session` with every slider value moved into its range, and a note per value moved."""
    notes = []
    knobs = session.knobs
    for name, rng in KNOB_RANGES.items():
        value = getattr(knobs, name)
        if not rng.contains(value):
            knobs = replace(knobs, **{name: rng.clamp(value)})
            notes.append(f"{rng.label} = {value:g} is outside [{rng.low:g}, {rng.high:g}]; clamped")
    samples = session.samples
    if not SAMPLES.contains(samples):
        samples = int(SAMPLES.clamp(samples))
        notes.append(f"samples = {session.samples} is outside [1, {SAMPLES.high:g}]; clamped")
    chunks = session.rollout_chunks
    if not ROLLOUT.contains(chunks):
        chunks = int(ROLLOUT.clamp(chunks))
        notes.append(
            f"{ROLLOUT.label} = {session.rollout_chunks} is outside "
            f"[{ROLLOUT.low:g}, {ROLLOUT.high:g}]; clamped"
        )
    attractors = tuple(
        a if FIELD_SIZE.contains(a.sigma) else replace(a, sigma=FIELD_SIZE.clamp(a.sigma))
        for a in session.attractors
    )
    repellers = tuple(
        r if FIELD_SIZE.contains(r.radius) else replace(r, radius=FIELD_SIZE.clamp(r.radius))
        for r in session.repellers
    )
    for old, new in zip(session.attractors, attractors, strict=True):
        if old != new:
            notes.append(f"{old.name} σ_S = {old.sigma:g} is outside the σ_S range; clamped")
    for old, new in zip(session.repellers, repellers, strict=True):
        if old != new:
            notes.append(f"{old.name} radius = {old.radius:g} is outside its range; clamped")
    fixed = replace(
        session,
        knobs=knobs,
        samples=samples,
        rollout_chunks=chunks,
        attractors=attractors,
        repellers=repellers,
    )
    return fixed, notes


def save_session(session: Session, path: str | os.PathLike[str]) -> None:
    """Writes `session` atomically (replacing the file); a session that `load_session` would
    refuse (two attractors of one name, a NaN σ, say) raises its ConfigError, naming the file
    and the field, and nothing is written."""
    document = session.to_json()
    _read_session(document, str(path))
    write_atomically(path, json.dumps(document, indent=1) + "\n", overwrite=True)


def load_session(path: str | os.PathLike[str]) -> Session:
    return session_from_json(read_json_file(path), str(path))


def open_session(path: str | os.PathLike[str]) -> Session:
    """The session saved at `path`; a fresh one when there is none. A file that cannot be read
    is set aside as NAME.bad-<timestamp> (never deleted) with a warning, so the studio starts."""
    p = Path(path)
    if not p.exists():
        return Session()
    try:
        return load_session(p)
    except (ConfigError, ValueError, OSError) as error:  # UnicodeDecodeError is a ValueError
        aside = p.with_name(f"{p.name}.bad-{time.strftime('%Y%m%d-%H%M%S')}")
        k = 1
        while aside.exists():
            aside = p.with_name(f"{p.name}.bad-{time.strftime('%Y%m%d-%H%M%S')}-{k}")
            k += 1
        p.rename(aside)
        log.warning("%s; set aside as %s, starting a fresh session", error, aside)
        return Session()
