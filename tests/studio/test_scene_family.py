"""Scene families: layouts drawn per seed inside the generator's ranges, the schema's errors, and
the fairness filter that keeps only layouts the obstacle-aware expert solves."""

from __future__ import annotations

import copy
import json
import math
from typing import Any

import numpy as np
import pytest

from energies.validation import ConfigError
from studio.bench.solvability import CLEARANCE, expert_check
from studio.paths import scenes_dir
from studio.sim import families
from studio.sim.expert import distance_to
from studio.sim.scene import Scene, from_json, load_named, shipped_scenes, to_json
from studio.sim.scene_family import COLOURS, CUBE_EDGE, GAP

FAMILIES = [n for n in shipped_scenes() if n.startswith("family_")]
SEEDS = range(1000, 1040)


def document(name: str) -> dict[str, Any]:
    return json.loads((scenes_dir() / f"{name}.json").read_text())


def drawn(name: str, seed: int, attempt: int = 0) -> Scene:
    return load_named(name).randomised(seed, attempt)


def table_top(scene: Scene) -> float:
    return scene.table_centre[2] + scene.table_size[2] / 2


def bottom(obj) -> float:
    half = obj.size[2] / 2 if obj.shape == "box" else obj.height / 2
    return obj.position[2] - half


def test_there_are_four_families() -> None:
    assert FAMILIES == ["family_barrier", "family_choice", "family_clutter", "family_support"]


@pytest.mark.parametrize("name", FAMILIES)
def test_a_seed_draws_the_same_layout_every_time_and_another_seed_another(name: str) -> None:
    assert drawn(name, 1000) == drawn(name, 1000)
    layouts = {tuple(o.position for o in drawn(name, s).objects) for s in SEEDS}
    assert len(layouts) == len(SEEDS)
    assert drawn(name, 1000, 1) != drawn(name, 1000, 0)


@pytest.mark.parametrize("name", FAMILIES)
def test_every_layout_stands_on_the_table_and_names_its_target(name: str) -> None:
    """Objects rest on the table top (or the target on its platform), inside the table, clear
    of the robot's base; the instruction names the target's colour, which no other cube has."""
    generator = load_named(name).generator
    assert generator is not None
    for seed in SEEDS:
        scene = drawn(name, seed)
        top = table_top(scene)
        target = scene.target
        assert scene.task.instruction == f"pick up the {target.colour_name} cube"
        assert target.colour == COLOURS[target.colour_name]
        cubes = [o for o in scene.candidates()]
        assert len({c.colour_name for c in cubes}) == len(cubes)
        assert {c.colour_name for c in cubes} <= set(generator.colours)
        supports = [o for o in scene.objects if o.name.startswith("platform")]
        for obj in scene.objects:
            x, y, _ = obj.position
            assert abs(x - scene.table_centre[0]) <= scene.table_size[0] / 2
            assert abs(y - scene.table_centre[1]) <= scene.table_size[1] / 2
            if obj is target and supports:
                assert bottom(obj) == pytest.approx(max(bottom(p) + p.size[2] for p in supports))
            elif obj.name.endswith("_top"):  # a shelf's board, on its side walls
                sides = [o for o in scene.objects if o.name.startswith(obj.name[:-4] + "_side")]
                assert len(sides) == 2
                assert all(bottom(obj) == pytest.approx(s.position[2] * 2) for s in sides)
            else:
                assert bottom(obj) == pytest.approx(top, abs=1e-9), obj.name
            if obj.role in ("obstacle", "candidate"):
                assert math.dist((x, y), scene.robot_position[:2]) >= 0.22


@pytest.mark.parametrize("name", ["family_clutter", "family_choice"])
def test_drawn_posts_and_cubes_keep_their_distance_and_do_not_overlap(name: str) -> None:
    """Each post or crate footprint is at least GAP from every other drawn footprint; each
    post or distractor cube drawn around the target lies within its entry's distance range."""
    generator = load_named(name).generator
    assert generator is not None
    (variant,) = generator.variants
    around = [d for d in variant if not d.between]
    lo = min(d.distance[0] for d in around) - 1e-9
    hi = max(d.distance[1] for d in around) + 1e-9
    for seed in SEEDS:
        scene = drawn(name, seed)
        target = np.asarray(scene.target.position[:2])
        placed = []
        for obj in scene.objects:
            xy = np.asarray(obj.position[:2])
            if obj.shape == "cylinder":
                radius = obj.radius
            elif obj.role in ("target", "candidate"):
                radius = CUBE_EDGE * 0.75
            else:  # a crate, by the disc around its footprint
                radius = max(obj.size[:2]) * 0.71
            if obj is not scene.target and not obj.name.startswith("post_1"):
                assert lo <= np.linalg.norm(xy - target) <= hi, obj.name  # not between cubes
            placed.append((xy, radius))
        for i, (a, ra) in enumerate(placed):
            for b, rb in placed[:i]:
                assert np.linalg.norm(a - b) >= ra + rb + GAP - 1e-9


def test_a_barrier_wall_stands_between_the_robot_and_the_target() -> None:
    """Every wall is within ±0.9 rad (the wider of the two variants' ranges) of the line from
    the target to the robot, its face towards the target."""
    for seed in SEEDS:
        scene = drawn("family_barrier", seed)
        target = np.asarray(scene.target.position[:2])
        to_robot = np.asarray(scene.robot_position[:2]) - target
        walls = [o for o in scene.objects if o.name.startswith("wall_0")]
        assert walls
        for wall in walls:
            offset = np.asarray(wall.position[:2]) - target
            bearing = math.atan2(offset[1], offset[0]) - math.atan2(to_robot[1], to_robot[0])
            bearing = (bearing + math.pi) % (2 * math.pi) - math.pi
            assert abs(bearing) <= 0.9 + 1e-9
            facing = (wall.yaw - math.atan2(offset[1], offset[0]) + math.pi / 2) % math.pi
            assert facing == pytest.approx(math.pi / 2, abs=1e-9)


def test_a_pen_encloses_the_target_and_a_board_covers_it() -> None:
    kinds = set()
    for seed in SEEDS:
        scene = drawn("family_support", seed)
        target = scene.target
        walls = [o for o in scene.objects if o.name.startswith("pen")]
        boards = [o for o in scene.objects if o.name.startswith("board") and "top" in o.name]
        if walls:
            kinds.add("pen")
            assert len(walls) == 4
            # The target is inside: every ray from it in the table plane meets a wall.
            for angle in np.linspace(0.0, 2 * math.pi, 16, endpoint=False):
                ray = np.asarray(target.position) + np.outer(
                    np.linspace(0.0, 0.4, 200), [math.cos(angle), math.sin(angle), 0.0]
                )
                assert any(distance_to(w, w.position, ray).min() == 0.0 for w in walls)
        if boards:
            kinds.add("board")
            (board,) = boards
            assert distance_to(board, board.position, np.array([target.position]))[0] > 0.15
            assert bottom(board) > target.position[2]
            assert np.linalg.norm(np.subtract(board.position[:2], target.position[:2])) < 1e-9
        if target.position[2] > CUBE_EDGE / 2 + 1e-6:
            kinds.add("platform")
    assert kinds == {"pen", "board", "platform"}


def edited_family(edit) -> dict[str, Any]:
    doc = copy.deepcopy(document("family_choice"))
    edit(doc)
    return doc


@pytest.mark.parametrize(
    ("edit", "expected"),
    [
        (lambda d: d["generator"].update(colours=["red", "mauve"]), "generator.colours[1]"),
        (lambda d: d["generator"].update(colours=["red", "red"]), "must not repeat"),
        (lambda d: d["generator"].update(colours=["red", "green"]), "needs a colour"),
        (lambda d: d["generator"]["variants"][0][0].update(count=[2, 1]), "low <= high"),
        (lambda d: d["generator"]["variants"][0][0].update(kind="tower"), "kind"),
        (lambda d: d["generator"]["variants"][0][0].update(between=True), "kind post only"),
        (lambda d: d["generator"]["variants"][0][1].update(radius=[0, 0.02]), "low > 0"),
        (lambda d: d["generator"].update(variants=[]), "non-empty"),
        (lambda d: d.update(randomise={"target_from": ["red_cube"]}), "not from randomise"),
    ],
)
def test_a_bad_generator_is_refused_naming_its_field(edit, expected: str) -> None:
    with pytest.raises(ConfigError) as error:
        from_json(edited_family(edit), "bad_family.json")
    message = str(error.value)
    assert "bad_family.json" in message and expected in message, message


@pytest.mark.parametrize("name", FAMILIES)
def test_a_family_round_trips_through_its_schema(name: str) -> None:
    scene = load_named(name)
    assert from_json(to_json(scene), scene.source) == scene


# ----------------------------------------------------------------------------- fairness
@pytest.mark.slow
@pytest.mark.parametrize("name", FAMILIES)
def test_a_recorded_draw_is_the_first_one_the_expert_solves(name: str, one_torch_thread) -> None:
    """Re-checks one recorded seed whose first draw was refused: every earlier draw fails the
    expert, the recorded one passes, and load_named gives that layout."""
    scene = load_named(name)
    assert scene.kept is not None
    seed, attempt = next((s, a) for s, a in scene.kept.draws if a > 0)
    for earlier in range(attempt):
        assert not expert_check(scene.randomised(seed, earlier), seed)["solved"]
    kept = scene.randomised(seed, attempt)
    check = expert_check(kept, seed)
    assert check["success"] and check["clearance"] >= CLEARANCE
    assert load_named(name, seed) == kept


@pytest.mark.slow  # the expert tries every draw it is allowed
def test_a_family_the_expert_cannot_solve_is_refused(one_torch_thread, monkeypatch) -> None:
    """A pen 3 cm wide inside: the fingers cannot go down to the cube 3 cm clear of its walls."""
    doc = document("family_support")
    doc["generator"]["variants"] = [
        [{"kind": "pen", "distance": [0.03, 0.03], "height": [0.1, 0.1]}]
    ]
    scene = from_json(doc, "tight_pen.json")
    monkeypatch.setattr(families, "ATTEMPTS", 2)
    with pytest.raises(ConfigError, match="tight_pen.json: no layout for seed 1000"):
        families.fair_layout(scene, 1000)
    assert not expert_check(scene.randomised(1000, 0), 1000)["solved"]


@pytest.mark.parametrize("name", FAMILIES)
def test_each_family_file_records_its_fair_draws_for_its_generator(name: str) -> None:
    """The shipped tables were made for the generators as they are (an edited generator needs
    `omniguide bench families` again) and cover the reported seeds 0-49 and calibration seeds
    from 1000."""
    scene = load_named(name)
    assert scene.generator is not None and scene.kept is not None
    assert scene.kept.generator_sha256 == families.generator_digest(scene.generator)
    seeds = {seed for seed, _ in scene.kept.draws}
    assert set(range(50)) <= seeds and set(range(1000, 1020)) <= seeds
    assert all(0 <= attempt < families.ATTEMPTS for _, attempt in scene.kept.draws)
