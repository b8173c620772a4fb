"""The clutter scenes are fair: the obstacle-aware scripted expert completes each one in real
PyBullet physics with every Panda collision sphere at least 3 cm from every obstacle."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from studio.bench.solvability import CLEARANCE, SCENES, expert_episode
from studio.cli import build_parser
from studio.sim.expert import distance_to
from studio.sim.scene import SceneObject

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_distances_to_a_cylinder_and_a_yawed_box() -> None:
    post = SceneObject("post", "cylinder", (0.0, 0.0, 0.1), "obstacle", radius=0.02, height=0.2)
    points = np.array([[0.1, 0.0, 0.1], [0.0, 0.0, 0.3], [0.05, 0.0, 0.24], [0.0, 0.0, 0.1]])
    expected = [0.08, 0.1, 0.05, 0.0]  # side, above the top, off the rim (3-4-5), inside
    assert np.allclose(distance_to(post, post.position, points), expected)
    box = SceneObject(
        "box", "box", (0.0, 0.0, 0.0), "obstacle", yaw=np.pi / 4, size=(0.2, 0.2, 0.2)
    )
    corner = np.sqrt(2) * 0.1  # the yawed box's corner lies on the x axis
    assert np.allclose(distance_to(box, box.position, np.array([[corner + 0.05, 0, 0]])), 0.05)


@pytest.mark.parametrize("scene", SCENES)
@pytest.mark.parametrize("seed", [0, 1])
def test_expert_solves_each_clutter_scene_with_3_cm_clearance(scene: str, seed: int) -> None:
    episode = expert_episode(scene, seed)
    assert episode["success"], episode
    assert episode["clearance"] >= CLEARANCE, episode["clearances"]
    assert episode["solved"]


@pytest.mark.slow  # the bench command: expert episodes over seeds
def test_bench_command_prints_and_writes_rates(tmp_path: Path, capsys) -> None:
    out = tmp_path / "solvability.json"
    args = build_parser().parse_args(["bench", "solvability", "--seeds", "7", "--json", str(out)])
    assert args.run(args) == 0
    report = json.loads(out.read_text())
    assert report["seeds"] == [7, 7] and set(report["scenes"]) == set(SCENES)
    for figures in report["scenes"].values():
        assert figures["solved_rate"] in (0.0, 1.0) and len(figures["episodes"]) == 1
    printed = capsys.readouterr().out
    assert all(name in printed for name in SCENES)
