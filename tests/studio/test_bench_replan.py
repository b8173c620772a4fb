"""`omniguide bench replan`: its report on two scenes, checked against the repeats it kept and
against eval's own planner; the command's refusal of an existing --json file."""

from __future__ import annotations

import json
import statistics
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder
from studio.bench import replan as bench
from studio.bench import run_and_report
from studio.eval.conditions import make_planner
from studio.eval.experiments import default_config, recording_path
from studio.policies.checkpoint import load_policy
from studio.policies.observation import observe
from studio.rollout import EXECUTE, robot_model
from studio.scene import load_named
from studio.world import World
from studio.wrist_path import load as load_wrist_path

SCENES = ["drawer", "clutter_pick"]  # the drawer's guided planner follows its wrist recording
REPEATS = 3


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The bench on SCENES, written as the command writes it and read back."""
    path = tmp_path_factory.mktemp("replan") / "replan.json"
    run_and_report(lambda: bench.run(REPEATS, SCENES), bench.print_report, str(path), False)
    return json.loads(path.read_text())


def _states(scene: dict[str, Any]) -> list[dict[str, Any]]:
    return [scene, scene["later"]]


def test_every_scene_asked_for_is_measured_at_its_start_and_a_chunk_in(
    report: dict[str, Any],
) -> None:
    assert list(report["scenes"]) == SCENES
    assert report["repeats"] == REPEATS
    for name in SCENES:
        scene = report["scenes"][name]
        assert scene["later"]["steps"] == EXECUTE, name
        for state in _states(scene):
            for kind in bench.PLANNERS:
                assert len(state["repeats"][f"{kind}_ms"]) == REPEATS
                assert all(ms > 0 for ms in state["repeats"][f"{kind}_ms"])
            # the guided re-plan perceives and builds a field; the unguided one does neither
            assert "field" in state["guided_parts_ms"] and "field" not in state["unguided_parts_ms"]
            assert state["guided_chunk_same_every_repeat"] is True


def test_the_medians_and_the_ratio_are_those_of_the_kept_repeats(report: dict[str, Any]) -> None:
    ratios = []
    for name in SCENES:
        for state in _states(report["scenes"][name]):
            raw = state["repeats"]
            for kind in bench.PLANNERS:
                assert state[f"{kind}_ms"] == statistics.median(raw[f"{kind}_ms"]), name
                parts = raw[f"{kind}_parts_ms"]
                assert set(state[f"{kind}_parts_ms"]) == set(parts)
                for part, values in parts.items():
                    assert len(values) == REPEATS
                    assert state[f"{kind}_parts_ms"][part] == statistics.median(values), part
                # the parts lie inside the whole re-plan, repeat by repeat
                for i, total in enumerate(raw[f"{kind}_ms"]):
                    assert sum(v[i] for v in parts.values()) <= total, (name, kind, i)
            assert state["ratio"] == state["guided_ms"] / state["unguided_ms"]
        ratios.append(report["scenes"][name]["ratio"])
    assert report["ratios"]["worst"] == max(ratios)
    assert report["ratios"]["median"] == statistics.median(ratios)
    met = all(r <= bench.TARGET_RATIO for r in ratios) and max(ratios) <= bench.TARGET_WORST_RATIO
    assert report["ratios"]["met"] == met


@pytest.mark.parametrize("name", SCENES)
def test_the_guided_chunk_is_the_one_evals_full_planner_gives(
    report: dict[str, Any], name: str
) -> None:
    """Eval's planner built here by hand (make_planner, the task's config and wrist path), called
    on the scene's start state with the same seed, gives the bench's chunk to the bit."""
    policy = load_policy()
    scene = load_named(name, bench.SEED)
    drawer = scene.task.drawer if scene.task.kind == "drawer" else None
    recording = recording_path(name, drawer)
    path = load_wrist_path(recording) if recording is not None else None
    assert (path is not None) == (name == "drawer")
    config = default_config(name, policy.conditioned)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot_model(scene), policy.unnormalizer(context))
        planner = make_planner("full", policy, config, path, EXECUTE)
        generator = torch.Generator().manual_seed(bench.SEED)
        chunk = planner.plan(world, context, decoder, generator).actions
    measured = np.array(report["scenes"][name]["guided_chunk"])
    assert measured.shape == chunk.shape == (policy.spec.horizon, 8)
    assert np.array_equal(measured, chunk.astype(np.float64))


def test_a_scene_that_cannot_run_is_reported_with_its_reason(
    capsys: pytest.CaptureFixture[str],
) -> None:
    report = bench.run(1, ["no_such_scene"])
    error = report["scenes"]["no_such_scene"]["error"]
    assert "no scene 'no_such_scene'" in error
    assert "ratios" not in report  # nothing measured, no summary of nothing
    bench.print_report(report)
    assert f"no_such_scene          not measured: {error}" in capsys.readouterr().out


def test_the_command_refuses_an_existing_json_without_overwrite(tmp_path: Path) -> None:
    path = tmp_path / "replan.json"
    path.write_text("{}\n")
    done = subprocess.run(
        [sys.executable, "-m", "studio.cli", "bench", "replan", "--json", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1
    assert f"{path}: exists; pass --overwrite to replace it" in done.stderr
    assert "measured" not in done.stdout  # refused before measuring anything
    assert path.read_text() == "{}\n"
