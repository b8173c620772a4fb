"""A family's fair layouts: a seed keeps the first of its draws that the obstacle-aware expert
solves (success with every collision sphere at least studio.bench.solvability.CLEARANCE from
every obstacle), so no seed asks a policy for what a careful expert cannot do.

Each seed tries draws (seed, 0), (seed, 1), ... up to ATTEMPTS. The expert takes seconds, so a
family file carries the draws found for the seeds it is evaluated on ("kept", written by
`omniguide bench families`); a seed that is not listed, or a table made for another generator,
runs the expert, once per process.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from typing import Any

from energies.validation import ConfigError, dump
from studio.sim.scene import Scene
from studio.sim.scene_family import Generator, KeptDraws

ATTEMPTS = 12

_FOUND: dict[tuple[str, int], int] = {}


def generator_digest(generator: Generator) -> str:
    text = json.dumps(dump(Generator, generator), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def kept_attempt(scene: Scene, seed: int) -> int | None:
    """The draw the family file lists for `seed`, if its table is for this generator."""
    assert scene.generator is not None
    table = scene.kept
    if table is None or table.generator_sha256 != generator_digest(scene.generator):
        return None
    return dict(table.draws).get(seed)


def search(scene: Scene, seed: int) -> tuple[int, list[dict[str, Any]]]:
    """The first draw of `seed` the expert solves, and the expert's report on each draw tried."""
    from studio.bench.solvability import expert_check  # runs a World: imported when needed

    tried = []
    for attempt in range(ATTEMPTS):
        check = expert_check(scene.randomised(seed, attempt), seed)
        tried.append({"attempt": attempt, **check})
        if check["solved"]:
            return attempt, tried
    raise ConfigError(
        f"{scene.source}: no layout for seed {seed} that the obstacle-aware expert solves "
        f"in {ATTEMPTS} draws; the generator's ranges leave too little room"
    )


def fair_layout(scene: Scene, seed: int) -> Scene:
    """The layout of family `scene` for `seed`: its first draw the expert solves."""
    if scene.generator is None:
        raise ValueError(f"{scene.source}: not a family (it has no generator)")
    attempt = kept_attempt(scene, seed)
    if attempt is None:
        key = (generator_digest(scene.generator), seed)
        if key not in _FOUND:
            _FOUND[key] = search(scene, seed)[0]
        attempt = _FOUND[key]
    return scene.randomised(seed, attempt)


def with_kept(scene: Scene, found: dict[int, int]) -> Scene:
    """`scene` with `found` (seed -> draw) added to its table (a stale table is replaced)."""
    assert scene.generator is not None
    digest = generator_digest(scene.generator)
    old = scene.kept
    draws = dict(old.draws) if old is not None and old.generator_sha256 == digest else {}
    draws.update(found)
    return replace(scene, kept=KeptDraws(digest, tuple(sorted(draws.items()))))
