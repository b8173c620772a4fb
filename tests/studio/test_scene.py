"""Scene files: the shipped scenes, seeded randomisation, and errors that name file, field and form.

Bad documents are one-field edits of the shipped tabletop scene, so each case breaks one rule.
"""

from __future__ import annotations

import copy
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from energies.validation import ConfigError
from studio.paths import scenes_dir
from studio.sim.scene import from_json, load, load_named, shipped_scenes, to_json

SOURCE = "bad_scene.json"
SEEDS = range(40)
# Scenes whose seeds move placements (families draw whole layouts: test_scene_family.py).
PLACED = [n for n in shipped_scenes() if load_named(n).generator is None]


def shipped_document(name: str = "tabletop") -> dict[str, Any]:
    return json.loads((scenes_dir() / f"{name}.json").read_text())


def edited(edit) -> dict[str, Any]:
    """A deep copy of the tabletop document after `edit(doc)`."""
    doc = copy.deepcopy(shipped_document())
    edit(doc)
    return doc


def config_error(doc: object) -> str:
    with pytest.raises(ConfigError) as error:
        from_json(doc, SOURCE)
    return str(error.value)


def assert_names(message: str, path: str, expected: str) -> None:
    """The message reads '<source>: <path>: <expected form>...'."""
    assert message.startswith(f"{SOURCE}: {path}: "), message
    assert expected in message, message


# ----------------------------------------------------------------------------- shipped scenes
def test_the_shipped_scenes_are_the_nine_documented_and_four_families() -> None:
    assert shipped_scenes() == [
        "clutter_multi_choice",
        "clutter_pick",
        "drawer",
        "dynamic",
        "family_barrier",
        "family_choice",
        "family_clutter",
        "family_support",
        "multi_choice",
        "no_harm",
        "shelf_reach",
        "single_pick",
        "tabletop",
    ]


@pytest.mark.parametrize("name", shipped_scenes())
def test_shipped_scene_loads_with_cameras_and_a_named_target(name: str) -> None:
    """Each scene file validates, has >= 3 cameras and a task target that is one of its objects."""
    scene = load_named(name)
    assert scene.name == name
    assert scene.source == str(scenes_dir() / f"{name}.json")
    assert len(scene.cameras) >= 3
    assert len({c.name for c in scene.cameras}) == len(scene.cameras)
    names = [o.name for o in scene.objects]
    assert scene.task.target in names
    assert scene.target.name == scene.task.target
    if scene.task.kind == "drawer":
        assert scene.target.role == "articulated"
    else:  # a scene that draws its target lists it in target_from; the drawn one is "target"
        assert scene.target.role == "target" or scene.target.name in scene.target_from
        assert scene.randomised(3).target.role == "target"


@pytest.mark.parametrize("name", PLACED)
def test_randomised_is_deterministic_per_seed(name: str) -> None:
    scene = load_named(name)
    assert scene.randomised(7) == scene.randomised(7)
    assert load_named(name, seed=7) == scene.randomised(7)


@pytest.mark.parametrize("name", PLACED)
def test_randomised_differs_across_seeds(name: str) -> None:
    scene = load_named(name)
    assert scene.placements, "every shipped scene randomises some placement"
    a, b = scene.randomised(0), scene.randomised(1)
    for p in scene.placements:
        assert a.object(p.object).position[:2] != b.object(p.object).position[:2]


@pytest.mark.parametrize("name", PLACED)
def test_randomised_placements_stay_in_their_ranges_at_the_same_height(name: str) -> None:
    """x, y and yaw are drawn inside the declared [low, high] (x and y as offsets from the
    reference object's drawn position where a placement is relative to one); z never changes."""
    scene = load_named(name)
    for seed in SEEDS:
        moved = scene.randomised(seed)
        for p in scene.placements:
            before, after = scene.object(p.object), moved.object(p.object)
            x0, y0 = moved.object(p.relative_to).position[:2] if p.relative_to else (0.0, 0.0)
            x, y, z = after.position
            x, y = x - x0, y - y0
            eps = 1e-9  # x0 + offset - x0 need not give the offset back exactly ([a, a] ranges)
            assert p.x[0] - eps <= x <= p.x[1] + eps
            assert p.y[0] - eps <= y <= p.y[1] + eps
            assert p.yaw[0] <= after.yaw <= p.yaw[1]
            assert z == before.position[2]
        placed = {p.object for p in scene.placements}
        for before, after in zip(scene.objects, moved.objects, strict=True):
            if before.name not in placed:
                assert after.position == before.position and after.yaw == before.yaw


@pytest.mark.parametrize("name", ["multi_choice", "clutter_multi_choice"])
def test_target_from_picks_every_candidate_and_names_its_colour(name: str) -> None:
    """Over seeds each candidate becomes the target; exactly one role is 'target'; the
    instruction names the target's colour and no other candidate's."""
    scene = load_named(name)
    assert len(scene.target_from) == 3
    chosen = set()
    for seed in SEEDS:
        moved = scene.randomised(seed)
        target = moved.task.target
        chosen.add(target)
        roles = {o.name: o.role for o in moved.objects if o.name in scene.target_from}
        assert [n for n, r in roles.items() if r == "target"] == [target]
        assert all(r == "candidate" for n, r in roles.items() if n != target)
        colour = target.split("_")[0]
        assert moved.task.instruction == f"pick up the {colour} cube"
        others = {n.split("_")[0] for n in scene.target_from} - {colour}
        assert not any(re.search(rf"\b{o}\b", moved.task.instruction) for o in others)
    assert chosen == set(scene.target_from)


def test_scenes_without_target_from_keep_their_target() -> None:
    scene = load_named("tabletop")
    for seed in range(5):
        moved = scene.randomised(seed)
        assert moved.task.target == "red_cube"
        assert moved.object("red_cube").role == "target"
        assert moved.object("blue_cube").role == "candidate"
        assert moved.task.instruction == "pick up the red cube"


def test_drawer_from_gives_both_drawers_and_names_the_chosen_one() -> None:
    scene = load_named("drawer")
    drawers = set()
    for seed in SEEDS:
        task = scene.randomised(seed).task
        drawers.add(task.drawer)
        assert task.instruction == f"open the {task.drawer} drawer"
    assert drawers == {"top", "bottom"}


# ----------------------------------------------------------------------------- bad documents
def test_the_unedited_document_is_valid() -> None:
    """The base of every bad case below validates, so each error comes from its one edit."""
    assert from_json(edited(lambda d: None), SOURCE).name == "tabletop"


@pytest.mark.parametrize(
    ("value", "path", "expected"),
    [
        ("omniguide.config", "format", "must be 'omniguide.scene'"),
        (None, "format", "must be 'omniguide.scene'"),
    ],
)
def test_wrong_format(value: Any, path: str, expected: str) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["format"] = value

    assert_names(config_error(edited(edit)), path, expected)


@pytest.mark.parametrize("version", [2, 0, "1", 1.0, True, None])
def test_wrong_version(version: Any) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["version"] = version

    assert_names(config_error(edited(edit)), "version", "this build reads version 1")


def test_unknown_role() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["objects"][1]["role"] = "decoration"

    message = config_error(edited(edit))
    assert_names(message, "objects[1].role", "must be one of {obstacle, furniture, candidate")
    assert "'decoration'" in message


def test_unknown_shape() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["objects"][2]["shape"] = "cone"

    message = config_error(edited(edit))
    assert_names(message, "objects[2].shape", "must be one of {box, cylinder, sphere, urdf}")
    assert "'cone'" in message


@pytest.mark.parametrize(
    "colour", [[1.2, 0.1, 0.1, 1.0], [0.5, -0.1, 0.1, 1.0], [0.8, 0.1, 0.1], "red"]
)
def test_bad_colour(colour: Any) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["objects"][0]["colour"] = colour

    assert_names(
        config_error(edited(edit)), "objects[0].colour", "[r, g, b, a] with each in [0, 1]"
    )


def test_bad_table_colour() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["table"]["colour"] = [0.5, 0.4, 2.0, 1.0]

    assert_names(config_error(edited(edit)), "table.colour", "[r, g, b, a] with each in [0, 1]")


def test_task_target_that_is_not_an_object() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["task"]["target"] = "purple_cube"

    message = config_error(edited(edit))
    assert_names(message, "task.target", "must name an object")
    assert "red_cube" in message and "'purple_cube'" in message


def test_duplicate_object_names() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["objects"][3]["name"] = "blue_cube"

    message = config_error(edited(edit))
    assert_names(message, "objects[3].name", "must be unique among the objects")
    assert "'blue_cube'" in message


@pytest.mark.parametrize(
    ("where", "path"),
    [
        ((), "shadows"),
        (("objects", 0), "objects[0].weight"),
        (("cameras", 1), "cameras[1].zoom"),
        (("task",), "task.deadline"),
        (("table",), "table.legs"),
        (("robot",), "robot.payload"),
        (("randomise",), "randomise.lighting"),
        (("randomise", "placements", 0), "randomise.placements[0].z"),
    ],
)
def test_unknown_field(where: tuple[Any, ...], path: str) -> None:
    def edit(doc: dict[str, Any]) -> None:
        node: Any = doc
        for key in where:
            node = node[key]
        node[path.rsplit(".", 1)[-1]] = 1

    assert_names(config_error(edited(edit)), path, "is not a known field (known: ")


@pytest.mark.parametrize(
    ("reference", "expected"),
    [
        ("two_drawer_cabinet.urdf", "must start with 'pybullet:' or 'studio:'"),
        ("file:/tmp/cabinet.urdf", "must start with 'pybullet:' or 'studio:'"),
        ("studio:no_such_cabinet.urdf", "no such URDF 'studio:no_such_cabinet.urdf'"),
        ("pybullet:no_such_dir/robot.urdf", "no such URDF 'pybullet:no_such_dir/robot.urdf'"),
    ],
)
def test_bad_urdf_reference(reference: str, expected: str) -> None:
    def edit(doc: dict[str, Any]) -> None:
        cabinet = {"name": "cabinet", "shape": "urdf", "urdf": reference, "role": "articulated"}
        doc["objects"].append(cabinet | {"position": [0.7, 0.0, 0.0]})

    assert_names(config_error(edited(edit)), "objects[4].urdf", expected)


def test_good_urdf_references_resolve() -> None:
    """The prefixes the errors ask for do load (so the failures above are about the reference)."""

    def edit(doc: dict[str, Any]) -> None:
        duck = {"name": "duck", "shape": "urdf", "urdf": "pybullet:duck_vhacd.urdf"}
        doc["objects"].append(duck | {"position": [0.7, 0.3, 0.0], "role": "obstacle"})

    assert from_json(edited(edit), SOURCE).object("duck").urdf == "pybullet:duck_vhacd.urdf"


@pytest.mark.parametrize(("near", "far"), [(1.0, 0.5), (0.5, 0.5)])
def test_camera_with_far_not_beyond_near(near: float, far: float) -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["cameras"][2] |= {"near": near, "far": far}

    message = config_error(edited(edit))
    assert_names(message, "cameras[2]", "needs far > near")
    assert f"[{near}, {far}]" in message


def test_placement_range_with_low_above_high() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["randomise"]["placements"][1]["y"] = [-0.1, -0.25]

    message = config_error(edited(edit))
    assert_names(message, "randomise.placements[1].y", "must be [low, high] with low <= high")
    assert "[-0.1, -0.25]" in message


def test_placement_of_an_unknown_object() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["randomise"]["placements"][0]["object"] = "green_cube"

    assert_names(config_error(edited(edit)), "randomise.placements[0].object", "must name an")


def relative_post(doc: dict[str, Any], reference: str = "red_cube") -> None:
    """The tabletop's grey post placed 0.1-0.12 m in front of `reference`, after the cubes."""
    doc["randomise"]["placements"].append(
        {"object": "grey_post", "relative_to": reference, "x": [0.1, 0.12], "y": [-0.01, 0.01]}
    )


def test_a_relative_placement_follows_its_reference_object() -> None:
    scene = from_json(edited(relative_post), SOURCE)
    offsets = []
    for seed in SEEDS:
        moved = scene.randomised(seed)
        cube, post = moved.object("red_cube").position, moved.object("grey_post").position
        offsets.append((post[0] - cube[0], post[1] - cube[1]))
        assert post[2] == scene.object("grey_post").position[2]
    dx, dy = np.array(offsets).T
    assert dx.min() >= 0.1 and dx.max() <= 0.12 and dy.min() >= -0.01 and dy.max() <= 0.01
    assert dx.std() > 0.003  # drawn per seed, not fixed
    # the cube moves over far more than the offsets do, so the post moves with it
    cubes = np.array([scene.randomised(seed).object("red_cube").position[:2] for seed in SEEDS])
    assert np.ptp(cubes[:, 0]) > 0.1
    # the draws before it are unchanged: the cube lands where the unedited scene puts it
    plain = from_json(shipped_document(), SOURCE)
    assert all(
        scene.randomised(seed).object("red_cube") == plain.randomised(seed).object("red_cube")
        for seed in SEEDS
    )


@pytest.mark.parametrize(
    ("reference", "expected"),
    [
        ("green_cube", "must name another object"),
        ("grey_post", "must name another object"),
    ],
)
def test_relative_placement_to_a_missing_object_or_itself(reference: str, expected: str) -> None:
    message = config_error(edited(lambda doc: relative_post(doc, reference)))
    assert_names(message, "randomise.placements[2].relative_to", expected)


def test_relative_placement_to_an_object_placed_later() -> None:
    def edit(doc: dict[str, Any]) -> None:
        relative_post(doc)
        doc["randomise"]["placements"][2]["relative_to"] = "blue_cube"
        doc["randomise"]["placements"].insert(0, doc["randomise"]["placements"].pop(2))

    message = config_error(edited(edit))
    assert_names(message, "randomise.placements[0].relative_to", "placed by an earlier placement")


def test_no_harm_obstacles_stand_beside_and_behind_the_cube_within_the_barrier() -> None:
    """Short static obstacles on the table, 10-15 cm from the cube's surface (inside the 0.15 m
    barrier), never in front of it (between it and the robot at the origin)."""
    import pybullet as pb

    from studio.sim.world import World

    scene = load_named("no_harm")
    obstacles = [o for o in scene.objects if o.role == "obstacle"]
    assert len(obstacles) == 3
    assert {p.relative_to for p in scene.placements if p.object != "red_cube"} == {"red_cube"}
    for o in obstacles:
        height = o.size[2] if o.shape == "box" else o.height
        assert height <= 0.06 and o.position[2] == pytest.approx(height / 2)  # on the table
    for seed in range(10):
        moved = scene.randomised(seed)
        cube = np.array(moved.target.position)
        with World(moved) as world:
            for o in obstacles:
                offset = np.array(moved.object(o.name).position) - cube
                assert offset[0] >= -0.05, (seed, o.name, offset)
                closest = pb.getClosestPoints(
                    world.bodies["red_cube"],
                    world.bodies[o.name],
                    1.0,
                    physicsClientId=world.client,
                )
                gap = min(c[8] for c in closest)
                assert 0.1 <= gap <= 0.15, (seed, o.name, gap)


def test_malformed_json_file_names_the_file_and_the_place(tmp_path: Path) -> None:
    path = tmp_path / "broken.json"
    path.write_text('{"format": "omniguide.scene",\n "version": 1,,\n}')
    with pytest.raises(ConfigError) as error:
        load(path)
    message = str(error.value)
    assert message.startswith(f"{path}: not valid JSON (line 2, column "), message


def test_a_valid_file_loads_with_its_path_as_source(tmp_path: Path) -> None:
    path = tmp_path / "mine.json"
    path.write_text(json.dumps(shipped_document()))
    assert load(path).source == str(path)


def test_a_bad_file_names_itself_in_field_errors(tmp_path: Path) -> None:
    path = tmp_path / "mine.json"

    def edit(doc: dict[str, Any]) -> None:
        doc["objects"][1]["role"] = "decoration"

    path.write_text(json.dumps(edited(edit)))
    with pytest.raises(ConfigError) as error:
        load(path)
    assert str(error.value).startswith(f"{path}: objects[1].role: must be one of {{")


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "absent.json"
    with pytest.raises(ConfigError) as error:
        load(path)
    assert str(error.value).startswith(f"{path}: cannot read ("), str(error.value)


def test_unknown_shipped_scene_lists_the_shipped_ones() -> None:
    with pytest.raises(ConfigError) as error:
        load_named("kitchen")
    message = str(error.value)
    assert "'kitchen'" in message
    assert all(name in message for name in shipped_scenes())


def test_a_placed_dynamic_obstacle_appears_where_its_placement_puts_it() -> None:
    """dynamic's intruder follows the cube: it appears beside it, at the dynamic block's z."""
    scene = load_named("dynamic")
    assert scene.dynamic is not None
    for seed in SEEDS:
        moved = scene.randomised(seed)
        assert moved.dynamic is not None
        cube = np.array(moved.object("red_cube").position[:2])
        appear = np.array(moved.dynamic.position)
        assert appear[2] == scene.dynamic.position[2]
        assert 0.10 <= appear[1] - cube[1] <= 0.12 and abs(appear[0] - cube[0]) <= 0.011


# ----------------------------------------------------------------------------- one schema
@pytest.mark.parametrize("name", shipped_scenes())
def test_a_shipped_scene_round_trips_through_its_schema(name: str) -> None:
    """to_json writes through the schema load reads with: the document reads back equal."""
    scene = load_named(name)
    assert from_json(to_json(scene), scene.source) == scene
    assert from_json(json.loads(json.dumps(to_json(scene))), scene.source) == scene


@pytest.mark.parametrize(
    ("edit", "path", "expected"),
    [
        (
            lambda d: d["objects"][0]["position"].__setitem__(2, True),
            "objects[0].position",
            "[x, y, z]",
        ),
        (lambda d: d["cameras"][1].update(width=7), "cameras[1].width", "must be an integer >= 8"),
        (lambda d: d["cameras"][1].update(width=320.0), "cameras[1].width", "must be an integer"),
        (lambda d: d["robot"].update(start_q=[0.0] * 6), "robot.start_q", "a list of 7 finite"),
        (
            lambda d: d["randomise"].update(drawer_from=["top", "middle"]),
            "randomise.drawer_from[1]",
            "must be one of {top, bottom}",
        ),
        (lambda d: d["task"].update(lift="high"), "task.lift", "must be a finite number > 0"),
    ],
)
def test_the_schema_names_the_field_and_its_form(edit, path: str, expected: str) -> None:
    """Errors from the types themselves: the field path (to the list entry) and its form."""
    assert_names(config_error(edited(edit)), path, expected)


def test_a_urdf_object_without_its_urdf_says_so() -> None:
    def edit(doc: dict[str, Any]) -> None:
        doc["objects"].append(
            {"name": "cab", "shape": "urdf", "role": "articulated", "position": [0.7, 0, 0]}
        )

    assert_names(config_error(edited(edit)), "objects[4].urdf", "is required for shape urdf")
