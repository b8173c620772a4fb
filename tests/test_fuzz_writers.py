"""Every writer, made to fail midway, leaves each file it writes with its complete old content or
its complete new content, never a part, and leaves no temporary file beside it (issue: inputs that
cannot break it). The failure strikes at a random point of energies.files.write_atomically (the
data cut short by a full disk, fsync, chmod or the final rename) or in the writer's own
serialisation (a value it refuses); while it strikes, a reader of the target sees the old file.
Examples are few per property to keep the suite fast; hypothesis varies them per run.
"""

from __future__ import annotations

import errno
import json
import math
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from energies.config import AttractorTerm, ConfigError, GuidanceConfig
from energies.config import save as save_config
from energies.files import write_atomically
from studio.app.state import Session, save_session
from studio.bench import run_and_report
from studio.eval import trace
from studio.eval.report import write_report
from studio.eval.runner import summarise
from studio.perception.cloud import Cloud
from studio.perception.ply import PlyError, write_ply
from studio.policies import BasePolicy, ChunkTransformer, TransformerShape
from studio.policies.checkpoint import save_policy
from studio.wrist.path import WristPath
from studio.wrist.path import save as save_wrist

FUZZ = settings(
    max_examples=12, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

# Where the injected OSError strikes; "none" and "no hard links" (os.link refused, as on a file
# system without them) must succeed.
FAILURES = ("write", "fsync", "chmod", "rename")
OUTCOMES = (*FAILURES, "none", "no hard links")


@dataclass(frozen=True)
class Writer:
    """One writer: the files it writes in a folder, a write of version `v`, a refused value."""

    targets: tuple[str, ...]
    write: Callable[[Path, int, bool], Any]  # (folder, version, overwrite)
    bad: Callable[[Path, int, bool], Any]  # raises in serialisation
    always_replaces: bool = False  # no overwrite flag (the studio's session file)


def _text(v: int) -> str:
    rng = np.random.default_rng(v)
    return "".join(rng.choice(list("abcé€\n {}"), size=int(rng.integers(0, 3000))))


def _bytes(v: int) -> bytes:
    rng = np.random.default_rng(v)
    return rng.integers(0, 256, size=int(rng.integers(0, 5000)), dtype=np.uint8).tobytes()


def _attractor(weight: float) -> AttractorTerm:
    return AttractorTerm(weight=weight, target=(0.5, 0.0, 0.2), sigma=0.1)


def _wrist(v: int, last_stamp: float | None = None) -> WristPath:
    rng = np.random.default_rng(v)
    n = int(rng.integers(2, 30))
    stamps = np.arange(n, dtype=float) * 0.1
    if last_stamp is not None:
        stamps[-1] = last_stamp
    return WristPath(rng.uniform(-1.0, 1.0, (n, 3)), stamps, scene="tabletop")


def _cloud(v: int, bad: bool = False) -> Cloud:
    rng = np.random.default_rng(v)
    n = int(rng.integers(1, 400))
    points = rng.uniform(-1.0, 1.0, (n, 3)).astype(np.float32)
    if bad:
        points[n // 2, 1] = np.nan
    return Cloud(points, rng.integers(0, 256, (n, 3), dtype=np.uint8))


with torch.random.fork_rng():  # leaves the other tests' global generator as it was
    POLICY = BasePolicy(
        ChunkTransformer(TransformerShape(width=16, layers=1, heads=2, observation_tokens=1))
    )


def _report(v: int, rows: bool = True) -> dict[str, Any]:
    rng = np.random.default_rng(v)
    episodes = [
        {
            "task": "single_pick",
            "condition": "full",
            "label": "",
            "seed": s,
            "success": bool(rng.integers(2)),
            "safe": bool(rng.integers(2)),
            "timings": {"perception": 90.0, "field": 5.0, "policy": 7.0, "guidance": 14.0},
            "sampling_ms": float(rng.uniform(50, 200)),
            "control_hz": 8.0,
            "replans": 11,
            "achieved": None,
        }
        for s in range(int(rng.integers(1, 6)))
    ]
    report = {"title": "t", "command": "c", "trials": len(episodes), "seed": 0, "seconds": 1.0}
    report |= {"sweep": [], "episodes": episodes, "rows": summarise(episodes)}
    if not rows:  # results.json is written, then the Markdown table finds no rows
        del report["rows"]
    return report


def _trace(folder: Path, document: dict[str, Any], overwrite: bool) -> int:
    with pytest.MonkeyPatch.context() as patch:  # the episode itself is not what is tested
        patch.setattr(trace, "trace_episode", lambda *_: document)
        patch.setattr(trace, "show", lambda _: None)
        return trace.main("single_pick", "full", 0, GuidanceConfig(), None, folder, overwrite)


WRITERS = {
    "text": Writer(
        ("notes.txt",),
        lambda f, v, o: write_atomically(f / "notes.txt", _text(v), o),
        lambda f, v, o: write_atomically(f / "notes.txt", None, o),  # type: ignore[arg-type]
    ),
    "bytes": Writer(
        ("blob.bin",),
        lambda f, v, o: write_atomically(f / "blob.bin", _bytes(v), o),
        lambda f, v, o: write_atomically(f / "blob.bin", [1, 2], o),  # type: ignore[arg-type]
    ),
    "guidance config": Writer(
        ("guidance.json",),
        lambda f, v, o: save_config(
            GuidanceConfig(seed=v, terms=(_attractor(v % 7),)), f / "guidance.json", o
        ),
        lambda f, v, o: save_config(
            GuidanceConfig(seed=v, terms=(_attractor(math.nan),)), f / "guidance.json", o
        ),
    ),
    "wrist path": Writer(
        ("wrist.json",),
        lambda f, v, o: save_wrist(_wrist(v), f / "wrist.json", o),
        lambda f, v, o: save_wrist(_wrist(v, last_stamp=math.inf), f / "wrist.json", o),
    ),
    "session": Writer(
        ("session.json",),
        lambda f, v, o: save_session(
            replace(Session(), scene_seed=v, samples=1 + v % 8), f / "session.json"
        ),
        lambda f, v, o: save_session(replace(Session(), scene_seed=object()), f / "session.json"),
        always_replaces=True,
    ),
    "point cloud": Writer(
        ("scene.ply",),
        lambda f, v, o: write_ply(f / "scene.ply", _cloud(v), binary=v % 2 == 0, overwrite=o),
        lambda f, v, o: write_ply(f / "scene.ply", _cloud(v, bad=True), overwrite=o),
    ),
    "checkpoint": Writer(
        ("policy.pt",),
        lambda f, v, o: save_policy(POLICY, f / "policy.pt", {"version": v}, o),
        lambda f, v, o: save_policy(POLICY, f / "policy.pt", {"version": lambda: v}, o),
    ),
    "bench json": Writer(
        ("bench.json",),
        lambda f, v, o: run_and_report(lambda: {"v": v}, lambda _: None, str(f / "bench.json"), o),
        lambda f, v, o: run_and_report(
            lambda: {"v": object()}, lambda _: None, str(f / "bench.json"), o
        ),
    ),
    "eval trace": Writer(
        ("trace.json",),
        lambda f, v, o: _trace(f, {"seed": v, "steps": list(range(v % 50))}, o),
        lambda f, v, o: _trace(f, {"seed": v, "steps": [object()]}, o),
    ),
    "eval report": Writer(
        ("results.json", "results.md", "rates.png"),
        lambda f, v, o: write_report(_report(v), f, o),
        lambda f, v, o: write_report(_report(v, rows=False), f, o),
    ),
}


def _contents(folder: Path, writer: Writer) -> dict[str, bytes | None]:
    return {n: (folder / n).read_bytes() if (folder / n).exists() else None for n in writer.targets}


class _CutShort:
    """A file whose write stores the first `fraction` of the data, then fails as a full disk."""

    def __init__(self, file: Any, fraction: float, strike: Callable[[], None]) -> None:
        self.file, self.fraction, self.strike = file, fraction, strike

    def write(self, data: bytes) -> int:
        self.file.write(data[: int(self.fraction * len(data))])
        self.file.flush()
        self.strike()
        raise OSError(errno.ENOSPC, "No space left on device")

    def __getattr__(self, name: str) -> Any:
        return getattr(self.file, name)

    def __enter__(self) -> _CutShort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.file.close()


@contextmanager
def failing(where: str, fraction: float, strike: Callable[[], None]) -> Iterator[None]:
    """os functions that write_atomically calls, failing at `where` (after calling `strike`)."""

    def fail(*_: Any, **__: Any) -> None:
        strike()
        raise OSError(errno.EIO, f"injected failure at {where}")

    with pytest.MonkeyPatch.context() as patch:
        if where == "write":
            fdopen = os.fdopen
            patch.setattr(
                os, "fdopen", lambda *a, **k: _CutShort(fdopen(*a, **k), fraction, strike)
            )
        elif where == "fsync":
            patch.setattr(os, "fsync", fail)
        elif where == "chmod":
            patch.setattr(os, "chmod", fail)
        elif where == "rename":
            patch.setattr(os, "replace", fail)
            patch.setattr(os, "link", fail)
        elif where == "no hard links":
            patch.setattr(os, "link", lambda *_: _raise(OSError(errno.EPERM, "no hard links")))
        yield


def _raise(error: BaseException) -> None:
    raise error


@pytest.mark.parametrize("name", sorted(WRITERS))
@FUZZ
@given(
    has_old=st.booleans(),
    old=st.integers(0, 10**6),
    new=st.integers(0, 10**6),
    where=st.sampled_from(OUTCOMES),
    fraction=st.floats(0.0, 1.0),
    overwrite=st.booleans(),
)
def test_a_write_that_fails_midway_leaves_the_old_file_or_the_new_one(
    tmp_path, name, has_old, old, new, where, fraction, overwrite
):
    """Version `old` (or no file), then version `new` with a failure injected at `where`."""
    writer = WRITERS[name]
    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    reference = Path(tempfile.mkdtemp(dir=tmp_path))
    writer.write(reference, new, True)
    after = _contents(reference, writer)
    if has_old:
        writer.write(folder, old, True)
    before = _contents(folder, writer)
    seen: list[dict[str, bytes | None]] = []
    refused = has_old and not overwrite and not writer.always_replaces
    try:
        with failing(where, fraction, lambda: seen.append(_contents(folder, writer))):
            writer.write(folder, new, overwrite)
    except FileExistsError:
        assert refused
    except OSError as error:
        assert where in FAILURES and not refused, error
    else:
        assert where not in FAILURES and not refused
    now = _contents(folder, writer)
    if refused or where in FAILURES:  # (the eval report fails at its first file, results.json)
        assert now == before and all(s == before for s in seen)
        assert seen or refused  # the failure did strike
    else:
        assert now == after
    assert sorted(p.name for p in folder.iterdir()) == sorted(n for n in now if now[n] is not None)


@pytest.mark.parametrize("name", sorted(WRITERS))
@FUZZ
@given(has_old=st.booleans(), old=st.integers(0, 10**6), overwrite=st.booleans())
def test_a_value_the_writer_refuses_leaves_the_old_file(tmp_path, name, has_old, old, overwrite):
    """The refused value raises (a named error where it is bad input) and changes nothing, except
    that the eval report's results.json, written before its table failed, is the new one."""
    writer = WRITERS[name]
    folder = Path(tempfile.mkdtemp(dir=tmp_path))
    if has_old:
        writer.write(folder, old, True)
    before = _contents(folder, writer)
    with pytest.raises(Exception):  # noqa: B017 (each writer has its own; named ones below)
        writer.bad(folder, old, overwrite)
    now = _contents(folder, writer)
    if name == "eval report" and (overwrite or not has_old):
        written = json.loads(now["results.json"] or b"null")  # complete: it parses, all of it
        assert written == json.loads(json.dumps(_report(old, rows=False)))
        assert now["results.md"] == before["results.md"]
        assert now["rates.png"] == before["rates.png"]
    else:
        assert now == before
    assert sorted(p.name for p in folder.iterdir()) == sorted(n for n in now if now[n] is not None)


def test_refused_values_name_the_file_and_the_field(tmp_path):
    """A config or wrist path that its reader would refuse is not written; the error is the
    reader's, naming the file, the field and the expected form."""
    with pytest.raises(ConfigError, match=r"guidance.json: terms\[0\].weight: must be a finite"):
        WRITERS["guidance config"].bad(tmp_path, 0, False)
    with pytest.raises(ConfigError, match=r"wrist.json: timestamps\[\d+\]: must be a finite n"):
        WRITERS["wrist path"].bad(tmp_path, 0, False)
    with pytest.raises(PlyError, match=r"scene.ply: 1 of \d+ points are NaN"):
        WRITERS["point cloud"].bad(tmp_path, 0, False)
    with pytest.raises(TypeError, match=r"notes.txt: the data must be str or bytes, got NoneType"):
        WRITERS["text"].bad(tmp_path, 0, False)
    assert list(tmp_path.iterdir()) == []
