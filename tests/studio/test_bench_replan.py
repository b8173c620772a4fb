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
from studio.control.rollout import EXECUTE, robot_model
from studio.eval.conditions import make_planner
from studio.eval.experiments import default_config, recording_path
from studio.policies.checkpoint import load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import World
from studio.wrist.path import load as load_wrist_path

SCENES = ["drawer", "clutter_pick"]  # the drawer's guided planner follows its wrist recording
REPEATS = 3


# the bundled checkpoint keeps its first mode, so the bench times it past that choice too
STATES = {"scenes": "start", "one_thread": "start_one_thread", "later": "later", "kept": "kept"}


@pytest.fixture(scope="module")
def report(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The bench on SCENES, written as the command writes it and read back."""
    path = tmp_path_factory.mktemp("replan") / "replan.json"
    threads = torch.get_num_threads()
    run_and_report(lambda: bench.run(REPEATS, SCENES), bench.print_report, str(path), False)
    assert torch.get_num_threads() == threads  # the one-thread pass gave them back
    return json.loads(path.read_text())


def test_every_scene_is_measured_at_its_start_on_both_thread_counts_and_a_chunk_in(
    report: dict[str, Any],
) -> None:
    assert report["repeats"] == REPEATS
    for table, state in STATES.items():
        assert list(report[table]) == SCENES, table
        for name in SCENES:
            figures, kept = report[table][name], report["repeats_ms"][name][state]
            for kind in bench.PLANNERS:
                assert len(kept[f"{kind}_ms"]) == REPEATS
                assert all(ms > 0 for ms in kept[f"{kind}_ms"])
            # the guided re-plan builds a field (and the cameras run where a term needs them);
            # the unguided one does neither
            assert "guided_field_ms" in figures and "unguided_field_ms" not in figures
            assert "unguided_perception_ms" not in figures
            assert figures["guided_chunk_same_every_repeat"] is True
    for name in SCENES:
        assert report["later"][name]["steps"] == report["kept"][name]["steps"] == EXECUTE
        # one thread or two, the same chunk; a chunk later, another one
        start = report["scenes"][name]["guided_chunk_sha256"]
        assert report["one_thread"][name]["guided_chunk_sha256"] == start
        assert report["later"][name]["guided_chunk_sha256"] != start
    assert "guided_perception_ms" in report["scenes"]["clutter_pick"]
    # past its first choice the planner imagines no mode (a fresh one imagines four; the drawer
    # has one to choose, its instruction's) and builds the field again
    later, kept = report["later"]["clutter_pick"], report["kept"]["clutter_pick"]
    assert kept["guided_modes_ms"] < 0.1 * later["guided_modes_ms"]
    assert kept["guided_field_ms"] > 0.0


def test_the_medians_and_the_ratio_are_those_of_the_kept_repeats(report: dict[str, Any]) -> None:
    for table, state in STATES.items():
        for name in SCENES:
            figures, kept = report[table][name], report["repeats_ms"][name][state]
            timed = {k for k in figures if k.endswith("_ms")}
            assert timed == set(kept), (table, name)
            for key, values in kept.items():
                assert figures[key] == statistics.median(values), (table, name, key)
            assert figures["ratio"] == figures["guided_ms"] / figures["unguided_ms"]
            # the parts lie inside the whole re-plan, repeat by repeat
            for kind in bench.PLANNERS:
                parts = [
                    v for k, v in kept.items() if k.startswith(f"{kind}_") and k != f"{kind}_ms"
                ]
                for i, total in enumerate(kept[f"{kind}_ms"]):
                    assert sum(v[i] for v in parts) <= total + 0.01 * len(parts), (name, kind, i)
    for key, table in (("ratios", "scenes"), ("kept_ratios", "kept")):
        ratios = [report[table][name]["ratio"] for name in SCENES]
        assert report[key]["worst"] == max(ratios)
        assert report[key]["median"] == statistics.median(ratios)
        worst = max(ratios) <= bench.TARGET_WORST_RATIO
        assert report[key]["met"] == (all(r <= bench.TARGET_RATIO for r in ratios) and worst)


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
    assert chunk.shape == (policy.spec.horizon, 8)
    digest = bench.chunk_digest(chunk)[:16]
    assert report["scenes"][name]["guided_chunk_sha256"] == digest
    # the digest tells chunks apart: one action's last bit changed gives another
    nudged = chunk.copy()
    nudged[0, 0] = np.nextafter(nudged[0, 0], np.float32(np.inf))
    assert bench.chunk_digest(nudged)[:16] != digest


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


def test_the_command_on_cuda_without_a_cuda_device_says_so() -> None:
    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    done = subprocess.run(
        [sys.executable, "-m", "studio.cli", "bench", "replan", "--device", "cuda"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 2
    assert "--device cuda: no CUDA device" in done.stderr
