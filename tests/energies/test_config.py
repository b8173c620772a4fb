"""Guidance configs: exact round trips, atomic saving, validation errors that name the file, the
field and the expected form, and build_field/build_guidance against hand-built terms."""

from __future__ import annotations

import copy
import json
import os
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from energies.config import (
    AttractorTerm,
    CollisionTerm,
    ConfigError,
    DemoPathTerm,
    FieldConfig,
    FreezeConfig,
    GroupConfig,
    GuidanceConfig,
    NeutralConfig,
    OrientationTerm,
    RepellerConfig,
    SupportTerm,
    build_field,
    build_guidance,
    from_json,
    load,
    save,
)
from energies.field import SphereRepeller, VoxelDistanceField
from energies.sampler import SamplerSettings
from energies.terms import (
    ApproachOrientationEnergy,
    AttractorEnergy,
    CollisionEnergy,
    DemoPathEnergy,
)
from energies.trajectory import RobotTrajectory

F64 = torch.float64
THIRD = 1.0 / 3.0
TINY = 1e-300
LONG = 12345.678901234567


def full_config() -> GuidanceConfig:
    """Every term kind, two repellers, a non-default field and sampler, awkward floats."""
    return GuidanceConfig(
        terms=(
            CollisionTerm(
                name="collision",
                weight=0.1,
                barrier=THIRD,
                groups=(GroupConfig("fingers", TINY, 0.0), GroupConfig("arm", LONG, THIRD)),
            ),
            AttractorTerm(
                target=(0.1, THIRD, LONG), name="target", weight=5.0, sigma=THIRD, waypoints="last"
            ),
            OrientationTerm(target=(-0.1, TINY, 0.5), name="approach", weight=TINY, waypoints=7),
            DemoPathTerm(
                path=((0.0, 0.1, 0.2), (THIRD, 0.1, 0.25), (0.5, LONG, -TINY)),
                name="demo",
                weight=LONG,
                sigma=0.1,
                progress=1,
                timestamps=(0.0, TINY, THIRD),
                window=THIRD,
                alignment="strict",
            ),
            SupportTerm(name="table", weight=THIRD, height=-TINY, barrier=0.02),
        ),
        sampler=SamplerSettings(
            steps=7,
            init_selection=False,
            init_candidates=3,
            init_steps=4,
            denoise_guidance=False,
            clip=0.1,
            clip_scope="waypoint",
            clip_placement="term",
            jacobian="policy",
            init_lookahead=True,
        ),
        field=FieldConfig(
            voxel_size=THIRD, lower=(-1.0, -TINY, 0.1), upper=(1.0, 0.5, LONG), gradient="exact"
        ),
        repellers=(
            RepellerConfig("r1", (0.1, 0.2, THIRD), TINY),
            RepellerConfig("r2", (LONG, 0.0, -0.1), 0.0),
        ),
        seed=12345,
        neutral=NeutralConfig(gripper_open=THIRD, gripper_closed=0.1, target_border=TINY),
        freeze=FreezeConfig(enter=0.1, exit=THIRD),
    )


def valid_document() -> dict:
    """The full config as parsed JSON, to be broken one field at a time."""
    return copy.deepcopy(full_config().to_json())


def write(tmp_path: Path, document, name: str = "guidance.json") -> Path:
    """Writes a document (a dict, or raw text) to a file and returns its path."""
    path = tmp_path / name
    path.write_text(document if isinstance(document, str) else json.dumps(document))
    return path


def assert_load_error(path: Path, *fragments: str) -> None:
    """load(path) raises ConfigError whose message names the file and every fragment."""
    with pytest.raises(ConfigError) as raised:
        load(path)
    message = str(raised.value)
    assert str(path) in message, message
    for fragment in fragments:
        assert fragment in message, (fragment, message)


# ----------------------------------------------------------------------------- round trips


def test_round_trip_through_file_is_exact(tmp_path):
    """load(save(c)) == c for a config with every kind of setting and awkward floats."""
    config = full_config()
    path = tmp_path / "guidance.json"
    save(config, path)
    loaded = load(path)
    assert loaded == config
    # exact to the bit, not merely equal after rounding
    assert loaded.terms[1].target[2] == LONG and loaded.terms[3].timestamps[1] == TINY
    assert loaded.terms[1].sigma == THIRD and loaded.sampler.clip == 0.1


def test_round_trip_through_json_value_is_exact():
    """from_json(c.to_json()) == c, also after a JSON text round trip."""
    config = full_config()
    assert from_json(config.to_json()) == config
    assert from_json(json.loads(json.dumps(config.to_json()))) == config


def test_default_config_round_trips_and_minimal_document_gives_defaults():
    """The empty config round-trips; a document with only format and version is the default."""
    assert from_json(GuidanceConfig().to_json()) == GuidanceConfig()
    assert from_json({"format": "omniguide.guidance", "version": 2}) == GuidanceConfig()
    assert from_json({"format": "omniguide.guidance", "version": 1}) == GuidanceConfig()


def test_saved_file_is_strict_json_with_format_and_version(tmp_path):
    """The file parses as strict JSON (no NaN/Infinity) and carries format and version 2."""
    path = tmp_path / "guidance.json"
    save(full_config(), path)

    def refuse(constant: str):
        raise AssertionError(f"non-standard JSON constant {constant}")

    data = json.loads(path.read_text(), parse_constant=refuse)
    assert data["format"] == "omniguide.guidance" and data["version"] == 2
    assert [t["kind"] for t in data["terms"]] == [
        "collision",
        "attractor",
        "orientation",
        "demo_path",
        "support",
    ]
    assert data["terms"][3]["path"][1] == [THIRD, 0.1, 0.25]


# ----------------------------------------------------------------------------- saving


def test_save_refuses_to_overwrite_unless_asked(tmp_path):
    """A second save to the same path fails and keeps the file; overwrite=True replaces it;
    no temporary file is left in the folder either way."""
    path = tmp_path / "guidance.json"
    first = full_config()
    save(first, path)
    text = path.read_text()
    second = GuidanceConfig(seed=7)
    with pytest.raises(FileExistsError, match="overwrite"):
        save(second, path)
    assert path.read_text() == text
    assert sorted(os.listdir(tmp_path)) == ["guidance.json"]
    save(second, path, overwrite=True)
    assert load(path) == second
    assert sorted(os.listdir(tmp_path)) == ["guidance.json"]


def test_failed_save_leaves_no_temporary_file_and_keeps_old_file(tmp_path, monkeypatch):
    """If the final rename fails, the temporary file is removed and the old file is intact."""
    path = tmp_path / "guidance.json"
    save(full_config(), path)
    text = path.read_text()

    def broken_replace(src, dst):
        raise OSError("disk on fire")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="disk on fire"):
        save(GuidanceConfig(seed=3), path, overwrite=True)
    monkeypatch.undo()
    assert sorted(os.listdir(tmp_path)) == ["guidance.json"]
    assert path.read_text() == text


def test_save_creates_missing_folders(tmp_path):
    """Saving into a folder that does not exist yet creates it."""
    path = tmp_path / "a" / "b" / "guidance.json"
    save(full_config(), path)
    assert load(path) == full_config()


# ----------------------------------------------------------------------------- validation


@pytest.mark.parametrize("version", [3, 0, "2", None, True])
def test_wrong_version_is_rejected(tmp_path, version):
    """Any version but the integers 1 and 2 is refused, naming the field and the version read."""
    document = valid_document()
    document["version"] = version
    assert_load_error(write(tmp_path, document), "version", "versions [1, 2]", repr(version))


def test_missing_version_is_rejected(tmp_path):
    document = valid_document()
    del document["version"]
    assert_load_error(write(tmp_path, document), "version", "versions [1, 2]")


def test_wrong_format_is_rejected(tmp_path):
    document = valid_document()
    document["format"] = "omniguide.scene"
    assert_load_error(
        write(tmp_path, document), "format", "'omniguide.guidance'", "omniguide.scene"
    )


@pytest.mark.parametrize("sigma", [-0.1, 0.0])
def test_non_positive_sigma_is_rejected(tmp_path, sigma):
    document = valid_document()
    document["terms"][1]["sigma"] = sigma
    assert_load_error(write(tmp_path, document), "terms[1].sigma", "finite number > 0")


def test_unknown_term_kind_is_rejected(tmp_path):
    document = valid_document()
    document["terms"][2]["kind"] = "magnet"
    assert_load_error(
        write(tmp_path, document),
        "terms[2].kind",
        "one of {collision, support, attractor, orientation, demo_path}",
        "'magnet'",
    )


def test_target_with_two_numbers_is_rejected(tmp_path):
    document = valid_document()
    document["terms"][1]["target"] = [0.1, 0.2]
    assert_load_error(write(tmp_path, document), "terms[1].target", "[x, y, z]", "[0.1, 0.2]")


def test_nan_weight_is_rejected(tmp_path):
    """JSON's non-standard NaN literal parses in Python; the weight must still be finite."""
    document = valid_document()
    document["terms"][0]["weight"] = float("nan")
    text = json.dumps(document)
    assert "NaN" in text
    assert_load_error(write(tmp_path, text), "terms[0].weight", "finite number")


def test_negative_weight_is_rejected(tmp_path):
    document = valid_document()
    document["terms"][2]["weight"] = -1.0
    assert_load_error(write(tmp_path, document), "terms[2].weight", ">= 0")


def test_path_with_zero_points_is_rejected(tmp_path):
    document = valid_document()
    document["terms"][3]["path"] = []
    document["terms"][3]["timestamps"] = None
    document["terms"][3]["progress"] = 0
    assert_load_error(write(tmp_path, document), "terms[3].path", "non-empty list of [x, y, z]")


def test_path_point_with_wrong_length_is_rejected(tmp_path):
    document = valid_document()
    document["terms"][3]["path"][2] = [0.1, 0.2, 0.3, 0.4]
    assert_load_error(write(tmp_path, document), "terms[3].path[2]", "[x, y, z]")


@pytest.mark.parametrize("timestamps", [[0.0, 1.0], [0.0, 1.0, 2.0, 3.0], [0.0, 2.0, 1.0]])
def test_timestamps_not_matching_path_are_rejected(tmp_path, timestamps):
    """Timestamps must be one per path point (3 here) and non-decreasing."""
    document = valid_document()
    document["terms"][3]["timestamps"] = timestamps
    assert_load_error(
        write(tmp_path, document), "terms[3].timestamps", "null or 3 non-decreasing seconds"
    )


def test_progress_beyond_path_is_rejected(tmp_path):
    document = valid_document()
    document["terms"][3]["progress"] = 4
    assert_load_error(write(tmp_path, document), "terms[3].progress", "path length 3")


@pytest.mark.parametrize(
    ("place", "where"),
    [
        ("top", "colour"),
        ("sampler", "sampler.colour"),
        ("field", "field.colour"),
        ("term", "terms[2].colour"),
        ("repeller", "repellers[1].colour"),
    ],
)
def test_unknown_field_is_rejected(tmp_path, place, where):
    """An unknown key anywhere is refused, naming it and listing the known fields."""
    document = valid_document()
    target = {
        "top": document,
        "sampler": document["sampler"],
        "field": document["field"],
        "term": document["terms"][2],
        "repeller": document["repellers"][1],
    }[place]
    target["colour"] = "red"
    assert_load_error(write(tmp_path, document), where, "is not a known field (known: ")


def test_orientation_sigma_is_an_unknown_field(tmp_path):
    """An orientation term has no sigma: a misplaced field is refused, not ignored."""
    document = valid_document()
    document["terms"][2]["sigma"] = 0.1
    assert_load_error(write(tmp_path, document), "terms[2].sigma", "not a known field")


def test_duplicate_term_names_are_rejected(tmp_path):
    document = valid_document()
    document["terms"][3]["name"] = document["terms"][1]["name"]
    assert_load_error(write(tmp_path, document), "terms[3].name", "unique", "'target'")


def test_field_upper_below_lower_is_rejected(tmp_path):
    document = valid_document()
    document["field"]["upper"] = [1.0, -1.0, 5.0]
    assert_load_error(write(tmp_path, document), "field.upper", "must exceed field.lower")


def test_malformed_json_names_line_and_column(tmp_path):
    """A syntax error reports the line and column (here the second comma on line 3)."""
    text = '{\n  "format": "omniguide.guidance",\n  "version": 1,,\n  "terms": []\n}\n'
    assert_load_error(write(tmp_path, text), "not valid JSON", "line 3, column 16")


def test_missing_file_is_reported(tmp_path):
    assert_load_error(tmp_path / "nowhere.json", "cannot read")


def test_top_level_must_be_an_object(tmp_path):
    assert_load_error(write(tmp_path, "[1, 2, 3]"), "must be a JSON object")


def test_from_json_names_its_source():
    """from_json prefixes its errors with the source it is given."""
    document = valid_document()
    document["terms"][1]["sigma"] = -1.0
    with pytest.raises(ConfigError, match=r"^studio export: terms\[1\]\.sigma: must be"):
        from_json(document, source="studio export")


# ----------------------------------------------------------------------------- building


def small_config() -> GuidanceConfig:
    return GuidanceConfig(
        terms=(
            CollisionTerm(name="collision", weight=0.5, barrier=0.2),
            AttractorTerm(target=(0.3, 0.0, 0.2), name="target", weight=2.0, sigma=0.15),
            OrientationTerm(target=(0.3, 0.0, 0.2), name="approach", weight=0.3, waypoints="last"),
            DemoPathTerm(
                path=((0.0, 0.0, 0.3), (0.1, 0.0, 0.3), (0.2, 0.0, 0.3), (0.3, 0.0, 0.3)),
                name="demo",
                weight=1.5,
                sigma=0.07,
                progress=1,
            ),
        ),
        field=FieldConfig(voxel_size=0.05, lower=(-0.5, -0.5, 0.0), upper=(0.5, 0.5, 0.6)),
        repellers=(RepellerConfig("r1", (0.2, 0.1, 0.3), 0.05),),
    )


def scene_cloud() -> np.ndarray:
    rng = np.random.default_rng(1)
    return rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], size=(300, 3))


def query_trajectory() -> RobotTrajectory:
    g = torch.Generator().manual_seed(2)
    x = torch.tensor([0.0, 0.0, 0.3], dtype=F64) + 0.1 * torch.randn(
        2, 4, 3, dtype=F64, generator=g
    )
    rot, _ = torch.linalg.qr(torch.randn(2, 4, 3, 3, dtype=F64, generator=g))
    centres = x[:, :, None, :] + 0.05 * torch.randn(2, 4, 3, 3, dtype=F64, generator=g)
    radii = torch.tensor([0.02, 0.04, 0.03], dtype=F64)
    return RobotTrajectory(x, rot, centres, radii, torch.zeros(2, 4, dtype=F64))


def test_build_field_is_voxel_field_joined_with_repellers():
    """build_field is min(voxel field of the cloud over the config's box, each repeller)."""
    config = small_config()
    cloud = scene_cloud()
    field = build_field(config, cloud, dtype=F64)
    voxels = VoxelDistanceField.from_points(
        cloud, (-0.5, -0.5, 0.0), (0.5, 0.5, 0.6), 0.05, dtype=F64
    )
    repeller = SphereRepeller((0.2, 0.1, 0.3), 0.05)
    g = torch.Generator().manual_seed(4)
    points = torch.rand(200, 3, dtype=F64, generator=g) * torch.tensor([1.2, 1.2, 0.8]) - 0.6
    expected = torch.minimum(voxels(points), repeller(points))
    torch.testing.assert_close(field(points), expected, rtol=0, atol=1e-12)
    assert bool((voxels(points) < repeller(points)).any()) and bool(
        (voxels(points) > repeller(points)).any()
    )
    only_repellers = build_field(config, None, dtype=F64)
    torch.testing.assert_close(only_repellers(points), repeller(points), rtol=0, atol=0)


def test_build_guidance_matches_terms_built_by_hand():
    """build_guidance gives the configured names and weights, and energies equal to terms
    constructed directly from the same numbers."""
    config = small_config()
    field = build_field(config, scene_cloud(), dtype=F64)
    guidance = build_guidance(config, field)
    assert [(t.name, t.weight) for t in guidance.terms] == [
        ("collision", 0.5),
        ("target", 2.0),
        ("approach", 0.3),
        ("demo", 1.5),
    ]
    path = torch.tensor(
        [[0.0, 0.0, 0.3], [0.1, 0.0, 0.3], [0.2, 0.0, 0.3], [0.3, 0.0, 0.3]], dtype=F64
    )
    by_hand = {
        "collision": CollisionEnergy(field, barrier=0.2),
        "target": AttractorEnergy((0.3, 0.0, 0.2), sigma=0.15, waypoints="all"),
        "approach": ApproachOrientationEnergy((0.3, 0.0, 0.2), waypoints="last"),
        "demo": DemoPathEnergy(path, sigma=0.07, progress=1),
    }
    trajectory = query_trajectory()
    value = guidance(trajectory)
    for name, energy in by_hand.items():
        expected = energy(trajectory)
        assert bool((expected > 0).all()), name
        torch.testing.assert_close(value.terms[name], expected, rtol=1e-12, atol=0)
    weights = {"collision": 0.5, "target": 2.0, "approach": 0.3, "demo": 1.5}
    total = sum(weights[n] * by_hand[n](trajectory) for n in by_hand)
    torch.testing.assert_close(value.total, total, rtol=1e-12, atol=0)


def test_loaded_config_builds_the_same_guidance(tmp_path):
    """A saved-and-loaded config builds a guidance with the same energies as the original."""
    config = small_config()
    path = tmp_path / "guidance.json"
    save(config, path)
    cloud = scene_cloud()
    trajectory = query_trajectory()
    original = build_guidance(config, build_field(config, cloud, dtype=F64))(trajectory)
    reloaded_config = load(path)
    reloaded = build_guidance(reloaded_config, build_field(reloaded_config, cloud, dtype=F64))
    value = reloaded(trajectory)
    torch.testing.assert_close(value.total, original.total, rtol=0, atol=0)


@pytest.mark.parametrize("window", [-0.1, 0, "far", [0.1]])
def test_demo_window_must_be_positive_metres_or_null(window):
    doc = GuidanceConfig(terms=(DemoPathTerm(path=((0.0, 0.0, 0.0), (0.1, 0.0, 0.0))),)).to_json()
    assert doc["terms"][0]["window"] is None
    doc["terms"][0]["window"] = window
    with pytest.raises(ConfigError, match=r"terms\[0\]\.window"):
        from_json(doc, "w.json")


def test_a_version_1_document_reads_as_it_guided(tmp_path):
    """clip_mode norm/value became clip_scope chunk/entry with the summed placement; v1 had no
    neutral or freeze zone, and neither field is accepted in it."""
    for mode, scope in (("norm", "chunk"), ("value", "entry")):
        document = {"format": "omniguide.guidance", "version": 1, "sampler": {"clip_mode": mode}}
        config = from_json(document)
        assert config.sampler.clip_scope == scope and config.sampler.clip_placement == "sum"
        assert config.neutral == NeutralConfig() and config.freeze is None
    bad = {"format": "omniguide.guidance", "version": 1, "sampler": {"clip_scope": "chunk"}}
    assert_load_error(write(tmp_path, bad), "sampler.clip_scope", "not a known field")
    bad = {"format": "omniguide.guidance", "version": 1, "freeze": {"enter": 0.1, "exit": 0.2}}
    assert_load_error(write(tmp_path, bad), "freeze", "not a known field")
    bad = {"format": "omniguide.guidance", "version": 1, "sampler": {"init_lookahead": True}}
    assert_load_error(write(tmp_path, bad), "sampler.init_lookahead", "not a known field")


def test_a_document_without_init_lookahead_keeps_the_papers_selection():
    """Every shipped config predates the noise look-ahead: each reads with it off, and a document
    that leaves the key out reads as one that writes it false."""
    shipped = sorted((Path(__file__).resolve().parents[2] / "studio/eval/configs").glob("*.json"))
    assert shipped
    for path in shipped:
        assert "init_lookahead" not in json.loads(path.read_text()).get("sampler", {}), path
        assert load(path).sampler.init_lookahead is False, path
    document = valid_document()
    document["sampler"]["init_lookahead"] = False
    written = from_json(document)
    del document["sampler"]["init_lookahead"]
    assert from_json(document) == written


@pytest.mark.parametrize(
    ("change", "field", "expected"),
    [
        (
            lambda d: d["terms"][0]["groups"].update(toes={"barrier": 0.1}),
            "groups.toes",
            "sphere group",
        ),
        (lambda d: d["terms"][0]["groups"]["arm"].update(barrier=0), "barrier", "> 0"),
        (lambda d: d["terms"][4].update(height="low"), "terms[4].height", "finite number"),
        (lambda d: d["terms"][2].update(waypoints=0), "terms[2].waypoints", "integer k >= 1"),
        (lambda d: d["terms"][3].update(alignment="loose"), "alignment", "paper, strict"),
        (lambda d: d["neutral"].update(gripper_open=-1), "neutral.gripper_open", ">= 0"),
        (lambda d: d["freeze"].update(exit=0.05), "freeze.exit", ">= freeze.enter"),
    ],
)
def test_new_fields_are_validated(tmp_path, change, field, expected):
    document = valid_document()
    change(document)
    assert_load_error(write(tmp_path, document), field, expected)


def test_groups_and_the_support_plane_reach_the_energies():
    """The built collision term has per-sphere barriers from its groups (fingers 0.02, the rest
    the term's 0.15); the support term is a plane at the given height."""
    config = GuidanceConfig(
        terms=(
            CollisionTerm(barrier=0.15, groups=(GroupConfig("fingers", 0.02, 0.5),)),
            SupportTerm(barrier=0.03),
        )
    )
    guidance = build_guidance(config, SphereRepeller((0.0, 0.0, -5.0), 0.1), support_height=0.01)
    collision, support = (t.energy for t in guidance.terms)
    from energies.config import panda_sphere_links

    links = panda_sphere_links()
    fingers = [i for i, link in enumerate(links) if "finger" in link]
    assert len(fingers) == 4
    assert torch.all(collision.barrier[fingers] == 0.02)
    assert float(collision.barrier.sum()) == pytest.approx(0.02 * 4 + 0.15 * 57)
    assert float(support.field(torch.tensor([0.0, 0.0, 0.25]))) == pytest.approx(0.24)
    with pytest.raises(ValueError, match="height null"):
        build_guidance(config, SphereRepeller((0.0, 0.0, -5.0), 0.1))


# ----------------------------------------------------------------------------- one schema


def test_the_schema_names_the_element_inside_a_list(tmp_path):
    """A bad entry inside a list is named by its index, with the form of the entry."""
    document = valid_document()
    document["terms"][3]["timestamps"][1] = "soon"
    assert_load_error(
        write(tmp_path, document), "terms[3].timestamps[1]: must be a finite number, got 'soon'"
    )
    document = valid_document()
    document["terms"][3]["path"][1][2] = "high"
    assert_load_error(write(tmp_path, document), "terms[3].path[1]: must be [x, y, z]", "'high'")
    document = valid_document()
    document["terms"][0] = "collision"
    assert_load_error(
        write(tmp_path, document),
        "terms[0]: must be an object with kind one of {collision, support, attractor, "
        "orientation, demo_path}, got 'collision'",
    )


@pytest.mark.parametrize(
    ("place", "value", "where", "expected"),
    [
        ("steps", "10", "sampler.steps", "must be an integer >= 1, got '10'"),
        ("steps", 2.0, "sampler.steps", "must be an integer >= 1, got 2.0"),
        ("init_selection", 1, "sampler.init_selection", "must be true or false, got 1"),
        ("clip", 0, "sampler.clip", "must be a finite number > 0, got 0"),
        ("clip_scope", "row", "sampler.clip_scope", "must be one of {chunk, waypoint, entry}"),
        ("init_lookahead", "yes", "sampler.init_lookahead", "must be true or false, got 'yes'"),
    ],
)
def test_the_sampler_reads_strictly_with_sampler_settings_fields(
    tmp_path, place, value, where, expected
):
    """The sampler section is SamplerSettings' fields, read as JSON types (no "10" for 10)."""
    document = valid_document()
    document["sampler"][place] = value
    assert_load_error(write(tmp_path, document), f"{where}: {expected}")


def test_written_keys_are_the_dataclass_fields_and_nothing_else_is_read():
    """What to_json writes for each part is its dataclass's fields (one definition for both
    directions), and each part refuses a key that is not one of them."""
    from dataclasses import fields

    document = valid_document()
    parts = {
        "": (document, GuidanceConfig, {"format", "version"}),
        "sampler": (document["sampler"], SamplerSettings, set()),
        "field": (document["field"], FieldConfig, set()),
        "neutral": (document["neutral"], NeutralConfig, set()),
        "freeze": (document["freeze"], FreezeConfig, set()),
        "repellers[0]": (document["repellers"][0], RepellerConfig, set()),
    }
    for i, term in enumerate(full_config().terms):
        parts[f"terms[{i}]"] = (document["terms"][i], type(term), set())
    for where, (node, schema, envelope) in parts.items():
        assert set(node) == {f.name for f in fields(schema)} | envelope, where
        bad = copy.deepcopy(document)
        target = bad
        for step in where.replace("[", ".").replace("]", "").split(".") if where else []:
            target = target[int(step)] if step.isdigit() else target[step]
        target["surplus"] = 1
        with pytest.raises(ConfigError, match=rf"{re.escape(where)}\.?surplus: is not a known"):
            from_json(bad, "c.json")
