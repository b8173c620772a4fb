"""A guidance config that extends another: only what differs is written.

    {"format": "omniguide.guidance", "version": 2, "extends": "semantic.json",
     "terms": [{"name": "attractor", "weight": 1.0}]}

is semantic.json with its attractor's weight 1. The named file lies beside the extending one
(a relative path from its folder) and may extend another in turn. Merging, the extending
document's fields over the base's (the base read and validated first, then written whole, so a
version 1 base reads as version 2):
- objects ("sampler", "field", "neutral", "freeze", a collision term's "groups") merge key by key;
- "terms" and "repellers" merge by "name": an entry naming one of the base's merges into it (a
  different "kind" replaces it), any other is appended; a term is switched off with weight 0;
- everything else (numbers, strings, null, other lists such as a path) replaces the base's.
The merged document is then validated as a whole, so an error names the extending file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from energies.validation import ConfigError

EXTENDS = "extends"
NAMED_LISTS = ("terms", "repellers")


def base_path(name: Any, source: str, folder: Path | None) -> Path:
    """The file an "extends" names, checked: a non-empty relative path from `folder`."""
    if not isinstance(name, str) or not name or Path(name).is_absolute():
        raise ConfigError(
            f"{source}: extends: must be the file name of another guidance config, relative "
            f"to this one's folder, got {name!r}"
        )
    if folder is None:
        raise ConfigError(
            f"{source}: extends: names a file beside this document, but it was read without a "
            f"folder to look in; write the config out whole, got {name!r}"
        )
    return folder / name


def resolve(
    body: dict[str, Any],
    source: str,
    folder: Path | None,
    chain: tuple[Path, ...],
    load_whole: Callable[[Path, tuple[Path, ...]], dict[str, Any]],
) -> dict[str, Any]:
    """`body` (a document without format and version) with its base's fields under it.

    load_whole(path, chain) reads the base as a whole validated body; `chain` holds the files
    already on the way here, so a cycle is refused and named."""
    if EXTENDS not in body:
        return body
    path = base_path(body[EXTENDS], source, folder)
    key = path.resolve()
    if key in chain:
        names = " -> ".join(p.name for p in (*chain, key))
        raise ConfigError(f"{source}: extends: the configs extend each other in a cycle ({names})")
    try:
        base = load_whole(path, (*chain, key))
    except ConfigError as error:  # named from the file that asked for it
        raise ConfigError(f"{source}: extends: {error}") from error
    own = {k: v for k, v in body.items() if k != EXTENDS}
    return merge(base, own)


def merge(base: Any, over: Any, key: str = "") -> Any:
    """`over` on top of `base` by the module's rules."""
    if key in NAMED_LISTS and isinstance(base, list) and isinstance(over, list):
        return _merge_named(base, over)
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = merge(base[k], v, k if not key else "") if k in base else v
        return out
    return over


def _merge_named(base: list[Any], over: list[Any]) -> list[Any]:
    out = list(base)
    at = {e["name"]: i for i, e in enumerate(base) if isinstance(e, dict) and "name" in e}
    for entry in over:
        i = at.get(entry.get("name")) if isinstance(entry, dict) else None
        if i is None:
            out.append(entry)
        elif "kind" in entry and entry["kind"] != out[i].get("kind"):
            out[i] = entry
        else:
            out[i] = merge(out[i], entry)
    return out
