"""Every reader, fed random bytes or a valid document with one part mutated, either returns a
value or raises a ValueError naming the file: never another exception (issue: inputs that cannot
break it). Examples are few per property to keep the suite fast; hypothesis varies them per run.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from energies.config import load as load_config
from studio import paths
from studio.app.clouds import load_cloud_bytes
from studio.app.state import Session, load_session
from studio.app.wrist_import import parse_wrist_file
from studio.configs import shipped_config
from studio.perception.cloud import Cloud
from studio.perception.ply import write_ply
from studio.sim.scene import load as load_scene
from studio.wrist.path import load as load_wrist

FUZZ = settings(
    max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)

json_values = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**6), 10**6)
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: (
        st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4)
    ),
    max_leaves=12,
)


def _paths(node: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key path into a JSON tree."""
    found = [prefix]
    if isinstance(node, dict):
        for k, v in node.items():
            found += _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            found += _paths(v, (*prefix, i))
    return found


@st.composite
def mutated(draw, document: Any) -> Any:
    """The document with one value replaced by random JSON, or one key or item removed."""
    doc = copy.deepcopy(document)
    where = draw(st.sampled_from(_paths(doc)[1:]))
    parent = doc
    for key in where[:-1]:
        parent = parent[key]
    if draw(st.booleans()):
        parent[where[-1]] = draw(json_values)
    else:
        del parent[where[-1]]
    return doc


def _named_or_value(read, path: Path) -> None:
    try:
        read(path)
    except ValueError as error:  # ConfigError, PlyError, SceneError are ValueErrors
        assert path.name in str(error), str(error)


def _write(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


def _documents() -> dict[str, Any]:
    config = shipped_config("composition.json").to_json()  # written whole: no "extends"
    scene = json.loads((paths.scenes_dir() / "clutter_pick.json").read_text())
    wrist = json.loads((paths.recordings_dir() / "drawer_top.json").read_text())
    wrist["positions"] = wrist["positions"][:5]
    if wrist.get("timestamps"):
        wrist["timestamps"] = wrist["timestamps"][:5]
    session = Session().to_json()
    return {"config": config, "scene": scene, "wrist": wrist, "session": session}


DOCUMENTS = _documents()
READERS = {"config": load_config, "scene": load_scene, "wrist": load_wrist, "session": load_session}


@pytest.mark.parametrize("kind", sorted(READERS))
@FUZZ
@given(data=st.binary(max_size=300))
def test_random_bytes_give_a_named_error(tmp_path, kind, data):
    _named_or_value(READERS[kind], _write(tmp_path, f"{kind}.json", data))


@pytest.mark.parametrize("kind", sorted(READERS))
@FUZZ
@given(data=st.data())
def test_a_mutated_valid_document_gives_a_value_or_a_named_error(tmp_path, kind, data):
    document = data.draw(mutated(DOCUMENTS[kind]))
    text = json.dumps(document)  # NaN/Infinity appear as JSON's non-standard constants
    _named_or_value(READERS[kind], _write(tmp_path, f"{kind}.json", text.encode()))


@FUZZ
@given(suffix=st.sampled_from([".json", ".csv", ".npy"]), data=st.binary(max_size=300))
def test_imported_wrist_files_give_a_value_or_a_named_error(suffix, data):
    try:
        parse_wrist_file(f"hand{suffix}", data)
    except ValueError as error:
        assert f"hand{suffix}" in str(error)


def _valid_ply(tmp_path: Path) -> bytes:
    points = np.random.default_rng(0).uniform(-1, 1, (20, 3)).astype(np.float32)
    colours = np.full((20, 3), 100, np.uint8)
    path = write_ply(tmp_path / "valid.ply", Cloud(points, colours), binary=False, overwrite=True)
    return path.read_bytes()


@FUZZ
@given(data=st.data())
def test_clouds_give_a_value_or_a_named_error(tmp_path, data):
    valid = _valid_ply(tmp_path)
    choice = data.draw(st.sampled_from(["random", "truncated", "flipped"]))
    if choice == "random":
        content = data.draw(st.binary(max_size=400))
    elif choice == "truncated":
        content = valid[: data.draw(st.integers(0, len(valid) - 1))]
    else:
        at = data.draw(st.integers(0, len(valid) - 1))
        content = valid[:at] + bytes([data.draw(st.integers(0, 255))]) + valid[at + 1 :]
    suffix = data.draw(st.sampled_from([".ply", ".pcd"]))
    try:
        loaded = load_cloud_bytes(f"scan{suffix}", content)
    except ValueError as error:
        assert f"scan{suffix}" in str(error), str(error)
    else:
        assert np.isfinite(loaded.points).all() and len(loaded.points) > 0


def test_the_inputs_fuzzing_found_give_named_errors(tmp_path):
    """Found by the properties above: a config that is not UTF-8, an empty .npy wrist file, a CSV
    wrist file with a stray carriage return and NUL (each used to raise a bare library error)."""
    with pytest.raises(ValueError, match="config.json: not UTF-8"):
        load_config(_write(tmp_path, "config.json", b"\x80"))
    with pytest.raises(ValueError, match="hand.npy: not a NumPy array file"):
        parse_wrist_file("hand.npy", b"")
    with pytest.raises(ValueError, match="hand.csv: "):
        parse_wrist_file("hand.csv", b"\r\x00")
