"""Wrist path files: exact round trip, validation that names the field, the anchor's shift."""

import json
import os
import stat

import numpy as np
import pytest

from energies.validation import ConfigError
from studio.wrist.path import WristPath, from_json, load, save


def _path() -> WristPath:
    t = np.linspace(0.0, 1.0, 7)
    positions = np.stack([0.3 + 0.1 * t, 0.05 * np.sin(3 * t), 0.4 - 0.2 * t], axis=1)
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (7, 1))
    return WristPath(positions, t * 2.0, quats, "drawer", "cabinet", (0.74, 0.0, 0.0))


def test_round_trip_is_exact_and_file_is_readable(tmp_path):
    original = _path()
    target = tmp_path / "wrist.json"
    save(original, target)
    back = load(target)
    assert np.array_equal(back.positions, original.positions)
    assert np.array_equal(back.timestamps, original.timestamps)
    assert np.array_equal(back.orientations, original.orientations)
    assert (back.scene, back.anchor, back.anchor_position) == ("drawer", "cabinet", (0.74, 0, 0))
    assert stat.S_IMODE(os.stat(target).st_mode) & stat.S_IRGRP  # not mkstemp's 0600
    with pytest.raises(FileExistsError):
        save(original, target)


def test_placed_follows_the_anchor():
    p = _path()
    moved = p.placed(np.array([0.78, -0.05, 0.0]))
    assert np.allclose(moved - p.positions, [0.04, -0.05, 0.0])
    assert np.array_equal(p.placed(None), p.positions)


@pytest.mark.parametrize(
    ("change", "field"),
    [
        (lambda d: d.update(positions=[[0.1, 0.2, 0.3]]), "positions"),  # one point
        (lambda d: d.update(positions=[[0.1, 0.2], [0.3, 0.4]]), "positions"),  # wrong columns
        (lambda d: d["positions"][2].__setitem__(1, float("nan")), "positions"),
        (lambda d: d.update(version=2), "version"),
        (lambda d: d.update(timestamps=d["timestamps"][::-1]), "timestamps"),
        (lambda d: d.update(timestamps=d["timestamps"][:3]), "timestamps"),
        (lambda d: d.update(orientations=d["orientations"][:3]), "orientations"),
        (lambda d: d.update(colour="red"), "colour"),
    ],
)
def test_bad_files_name_the_field(tmp_path, change, field):
    data = _path().to_json()
    change(data)
    target = tmp_path / "bad.json"
    target.write_text(json.dumps(data))
    with pytest.raises(ConfigError, match=field) as error:
        load(target)
    assert str(target) in str(error.value)


def test_from_json_rejects_other_formats():
    with pytest.raises(ConfigError, match="format"):
        from_json({"format": "omniguide.guidance", "version": 1, "positions": []})


def test_the_schema_names_the_row_and_takes_json_types_only():
    """A bad row is named by its index with its form; true is not a number, nor a version."""
    data = _path().to_json()
    data["positions"][3] = [0.1, True, 0.2]
    with pytest.raises(ConfigError, match=r"^w.json: positions\[3\]: must be \[x, y, z\], three"):
        from_json(data, "w.json")
    data = _path().to_json()
    data["orientations"][1] = [1.0, 0.0, 0.0]
    with pytest.raises(ConfigError, match=r"^w.json: orientations\[1\]: must be \[w, x, y, z\]"):
        from_json(data, "w.json")
    data = _path().to_json()
    data["version"] = True
    with pytest.raises(ConfigError, match=r"^w.json: version: this build reads version 1"):
        from_json(data, "w.json")


def test_a_path_without_the_optional_parts_writes_none_of_them(tmp_path):
    """Timestamps, orientations and anchor are left out when absent (not written as null),
    and the file reads back equal."""
    bare = WristPath(_path().positions)
    data = bare.to_json()
    assert set(data) == {"format", "version", "scene", "positions"} and data["scene"] is None
    target = tmp_path / "bare.json"
    save(bare, target)
    back = load(target)
    assert np.array_equal(back.positions, bare.positions)
    assert (back.timestamps, back.orientations, back.anchor) == (None, None, None)
