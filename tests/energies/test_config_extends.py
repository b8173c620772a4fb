"""A guidance config that extends another: the merge rules, checked against configs built by
hand with dataclasses.replace, and the errors for a bad "extends"."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pytest

from energies.config import (
    AttractorTerm,
    CollisionTerm,
    ConfigError,
    FreezeConfig,
    GroupConfig,
    GuidanceConfig,
    from_json,
    load,
    save,
)
from energies.sampler import SamplerSettings

ENVELOPE = {"format": "omniguide.guidance", "version": 2}
BASE = GuidanceConfig(
    terms=(
        CollisionTerm(
            name="collision",
            weight=10.0,
            barrier=0.15,
            groups=(GroupConfig("fingers", barrier=0.05, weight=1.0),),
        ),
        AttractorTerm(name="target", weight=5.0, target=(0.5, 0.0, 0.1), sigma=0.2),
    ),
    sampler=SamplerSettings(init_candidates=8, clip=1.0),
)


def _write(path: Path, document: dict) -> Path:
    path.write_text(json.dumps(document))
    return path


@pytest.fixture
def base_file(tmp_path: Path) -> Path:
    save(BASE, tmp_path / "base.json")
    return tmp_path / "base.json"


def test_objects_merge_key_by_key_and_named_terms_by_name(base_file: Path) -> None:
    child = _write(
        base_file.parent / "child.json",
        {
            **ENVELOPE,
            "extends": "base.json",
            "sampler": {"init_candidates": 1},
            "terms": [
                {"name": "collision", "groups": {"fingers": {"barrier": 0.02}}},
                {"name": "target", "weight": 1.0},
                {"kind": "attractor", "name": "second", "weight": 2.0, "target": [0, 0, 0.3]},
            ],
            "freeze": {"enter": 0.1, "exit": 0.15},
        },
    )
    collision, target = BASE.terms
    assert isinstance(collision, CollisionTerm)
    expected = replace(
        BASE,
        sampler=replace(BASE.sampler, init_candidates=1),
        terms=(
            replace(collision, groups=(GroupConfig("fingers", barrier=0.02, weight=1.0),)),
            replace(target, weight=1.0),
            AttractorTerm(name="second", weight=2.0, target=(0.0, 0.0, 0.3)),
        ),
        freeze=FreezeConfig(enter=0.1, exit=0.15),
    )
    assert load(child) == expected


def test_a_chain_of_bases_applies_in_order_and_a_new_kind_replaces(base_file: Path) -> None:
    middle = {**ENVELOPE, "extends": "base.json", "terms": [{"name": "target", "sigma": 0.1}]}
    _write(base_file.parent / "middle.json", middle)
    replaced = {"kind": "attractor", "name": "collision", "weight": 3.0, "target": [0, 0, 0]}
    top = {**ENVELOPE, "extends": "middle.json", "seed": 4, "terms": [replaced]}
    config = load(_write(base_file.parent / "top.json", top))
    target = replace(BASE.terms[1], sigma=0.1)
    own = AttractorTerm(name="collision", weight=3.0, target=(0.0, 0.0, 0.0))
    assert config == replace(BASE, seed=4, terms=(own, target))


def test_a_merged_error_names_the_extending_file_and_field(base_file: Path) -> None:
    child = _write(
        base_file.parent / "child.json",
        {**ENVELOPE, "extends": "base.json", "terms": [{"name": "target", "sigma": -1.0}]},
    )
    with pytest.raises(ConfigError, match=r"child\.json: terms\[1\]\.sigma"):
        load(child)


def test_a_cycle_a_missing_base_and_a_bad_name_are_refused(tmp_path: Path) -> None:
    a = _write(tmp_path / "a.json", {**ENVELOPE, "extends": "b.json"})
    _write(tmp_path / "b.json", {**ENVELOPE, "extends": "a.json"})
    with pytest.raises(ConfigError, match=r"cycle \(a\.json -> b\.json -> a\.json\)"):
        load(a)
    missing = _write(tmp_path / "m.json", {**ENVELOPE, "extends": "nowhere.json"})
    with pytest.raises(ConfigError, match=r"m\.json: extends: .*nowhere\.json: cannot read"):
        load(missing)
    for name in (3, "", str(tmp_path / "a.json")):
        bad = _write(tmp_path / "bad.json", {**ENVELOPE, "extends": name})
        with pytest.raises(ConfigError, match=r"bad\.json: extends: must be the file name"):
            load(bad)


def test_without_a_folder_extends_is_refused_and_with_one_is_found(base_file: Path) -> None:
    document = {**ENVELOPE, "extends": "base.json", "seed": 9}
    with pytest.raises(ConfigError, match="upload: extends: names a file beside"):
        from_json(document, "upload")
    assert from_json(document, "upload", base_file.parent) == replace(BASE, seed=9)


def test_a_saved_extending_config_is_written_whole(base_file: Path, tmp_path: Path) -> None:
    child = load(_write(tmp_path / "child.json", {**ENVELOPE, "extends": "base.json", "seed": 2}))
    save(child, tmp_path / "out" / "whole.json")
    written = json.loads((tmp_path / "out" / "whole.json").read_text())
    assert "extends" not in written and load(tmp_path / "out" / "whole.json") == child


def test_version_1_documents_cannot_extend(base_file: Path) -> None:
    old = _write(
        base_file.parent / "v1.json",
        {"format": "omniguide.guidance", "version": 1, "extends": "base.json"},
    )
    with pytest.raises(ConfigError, match=r"v1\.json: extends: is not a known field"):
        load(old)
