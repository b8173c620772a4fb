"""The term kinds: one table from which configs, the fused step, the planner and the studio read.

A kind is what a guidance config's `"kind"` names. Its entry says everything the rest of the
library and the studio need to know about it:

    schema    the frozen dataclass its config entry reads as (energies.validation's rules), with
              `name: str`, `weight: float` and `kind: Literal["<kind>"]`; energies.config's
              GuidanceConfig reads `terms` as the union of every registered kind's schema
    build     (entry, BuildInputs) -> the Energy the sampler runs (energies.guidance.Energy)
    energy    the Energy class build makes: how the fused step recognises the term
    reads     what the closed-loop planner fills in before each re-plan (see READS)

Adding a term kind is its own file (the energy, its schema and its build) and one entry: in
BUILTIN below for a kind that ships, or `register(TermKind(...))` from anywhere for one that does
not (a user's own term, or a test's); `unregister` takes it away again.

The fused step (energies/fused.py, fused_numpy.py and the C loops) is an optional, term-specific
accelerated implementation: a kind with one registers it with `accelerate` (fused.py does so for
the built-in kinds). A guidance with any term that has none is evaluated by the generic path, the
sampler's autograd through the decoder and Energy.__call__, which is also the reference the fused
step is tested against: a new kind works, and is exact, before anyone writes its fast path.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, Literal, Protocol

from energies.terms.attractor import AttractorEnergy, AttractorTerm, build_attractor
from energies.terms.collision import (
    CollisionEnergy,
    CollisionTerm,
    SupportTerm,
    build_collision,
    build_support,
)
from energies.terms.demo_path import DemoPathEnergy, DemoPathTerm, build_demo_path
from energies.terms.inputs import BuildInputs
from energies.terms.orientation import (
    ApproachOrientationEnergy,
    OrientationTerm,
    build_orientation,
)

# What a planner fills into an entry before each re-plan, by the entry's field names:
#   "obstacles": the perceived cloud becomes the field behind it (BuildInputs.field);
#   "target":    its `target` becomes the perceived target (and the term is left out while nothing
#                is seen, or once the gripper holds it);
#   "wrist_path": its `path` becomes the placed recording and `progress` the progress along it.
Read = Literal["obstacles", "target", "wrist_path"]
READS: tuple[Read, ...] = ("obstacles", "target", "wrist_path")


class TermSchema(Protocol):
    """What every kind's config entry has (a frozen dataclass)."""

    __dataclass_fields__: ClassVar[dict[str, Any]]
    name: str
    weight: float
    kind: str


@dataclass(frozen=True)
class TermKind:
    kind: str
    schema: type
    build: Callable[[Any, BuildInputs], Any]
    energy: type
    reads: tuple[Read, ...] = ()

    def __post_init__(self) -> None:
        unknown = set(self.reads) - set(READS)
        if unknown:
            raise ValueError(f"TermKind.reads must be among {READS}, got {sorted(unknown)}")
        default = getattr(self.schema, "__dataclass_fields__", {}).get("kind")
        if default is None or default.default != self.kind:
            raise ValueError(
                f"TermKind {self.kind!r}: its schema {self.schema.__name__} needs a field "
                f'kind: Literal["{self.kind}"] = "{self.kind}"'
            )


@dataclass(frozen=True)
class Accelerated:
    """A term's fast paths (energies/fused.py documents both signatures): `torch` makes the
    fused step's handler from the energy (None: not covered, e.g. a field it cannot read),
    `numpy` the host path's from the energy and that handler (None: the term runs in torch)."""

    torch: Callable[..., Any]
    numpy: Callable[..., Any] | None = None


BUILTIN: tuple[TermKind, ...] = (
    TermKind("collision", CollisionTerm, build_collision, CollisionEnergy, ("obstacles",)),
    # the table top as a plane of its own: its build reads BuildInputs.support_height
    TermKind("support", SupportTerm, build_support, CollisionEnergy),
    TermKind("attractor", AttractorTerm, build_attractor, AttractorEnergy, ("target",)),
    TermKind(
        "orientation", OrientationTerm, build_orientation, ApproachOrientationEnergy, ("target",)
    ),
    TermKind("demo_path", DemoPathTerm, build_demo_path, DemoPathEnergy, ("wrist_path",)),
)

_KINDS: dict[str, TermKind] = {k.kind: k for k in BUILTIN}
_ACCELERATED: dict[type, Accelerated] = {}
# Called after every register / unregister (energies.config remakes its file schema).
_LISTENERS: list[Callable[[], None]] = []


def register(entry: TermKind) -> None:
    """Adds a kind; a kind or schema already registered is refused (unregister it first)."""
    if entry.kind in _KINDS:
        raise ValueError(f"term kind {entry.kind!r} is already registered")
    if any(k.schema is entry.schema for k in _KINDS.values()):
        raise ValueError(f"schema {entry.schema.__name__} is already registered for another kind")
    _KINDS[entry.kind] = entry
    _changed()


def unregister(kind: str) -> None:
    """Removes a kind registered with register(), and its energy class's fast paths unless
    another kind makes the same class; the built-in kinds stay."""
    if kind not in _KINDS:
        raise KeyError(f"term kind {kind!r} is not registered; kinds: {names()}")
    if any(k.kind == kind for k in BUILTIN):
        raise ValueError(f"term kind {kind!r} is built in and cannot be unregistered")
    entry = _KINDS.pop(kind)
    if all(k.energy is not entry.energy for k in _KINDS.values()):  # a shared class keeps its own
        _ACCELERATED.pop(entry.energy, None)
    _changed()


def accelerate(energy: type, fast: Accelerated) -> None:
    """Registers the fused step's implementation of an Energy class (see the module doc)."""
    _ACCELERATED[energy] = fast


def acceleration(energy: Any) -> Accelerated | None:
    """The fast paths of this energy's exact class; None: the generic (autograd) path."""
    return _ACCELERATED.get(type(energy))


def on_change(listener: Callable[[], None]) -> None:
    _LISTENERS.append(listener)


def _changed() -> None:
    for listener in _LISTENERS:
        listener()


def names() -> tuple[str, ...]:
    """Every registered kind, the built-in ones first, in their order."""
    return tuple(_KINDS)


def kinds() -> tuple[TermKind, ...]:
    return tuple(_KINDS.values())


def kind(name: str) -> TermKind:
    if name not in _KINDS:
        raise KeyError(f"term kind must be one of {names()}, got {name!r}")
    return _KINDS[name]


def kind_of_energy(energy: Any) -> str | None:
    """The kind whose build makes an Energy of `energy`'s class, or None for an energy of none."""
    for entry in _KINDS.values():
        if isinstance(energy, entry.energy):
            return entry.kind
    return None


def kind_of(entry: TermSchema) -> TermKind:
    """The kind of a config entry."""
    return kind(entry.kind)


def reading(read: Read) -> tuple[str, ...]:
    """The kinds whose entries the planner fills with `read` (e.g. the kinds needing a target)."""
    return tuple(k.kind for k in _KINDS.values() if read in k.reads)
