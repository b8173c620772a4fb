"""The `omniguide` command line: help, `bench guidance` and its JSON report.

Timings depend on the machine, so no test asserts their values: only that they are there,
positive and finite.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

import studio

ROOT = Path(studio.__file__).resolve().parents[1]  # the checkout whose studio is tested
SETTING = {
    "batch": 8,
    "horizon": 16,
    "action_dim": 8,
    "steps": 10,
    "init_candidates": 8,
    "init_steps": 2,
}
TIMED = [
    "unguided_chunk",
    "guided_chunk_identity",
    "guided_chunk_policy",
    "step_kinematics",
    "step_energies",
    "guidance_step_overhead",
    "guidance_step_fused",
    "guided_chunk_identity_eager",
    "guided_chunk_policy_eager",
    "field_build_2cm",
    "field_build_1cm",
    "field_reuse_2cm",
]


def omniguide(*args: str) -> subprocess.CompletedProcess[str]:
    """Runs the CLI in a fresh interpreter, as the console script does."""
    return subprocess.run(
        [sys.executable, "-m", "studio.cli", *args], capture_output=True, text=True, timeout=120
    )


@pytest.fixture(scope="module")
def bench_report(
    tmp_path_factory: pytest.TempPathFactory,
) -> tuple[subprocess.CompletedProcess[str], Path]:
    """One `omniguide bench guidance --repeats 1 --json PATH --overwrite` run over an older file,
    shared by the report tests."""
    path = tmp_path_factory.mktemp("bench") / "guidance.json"
    path.write_text("an older report\n")
    return omniguide(
        "bench", "guidance", "--repeats", "1", "--json", str(path), "--overwrite"
    ), path


def test_help_lists_the_bench_subcommand() -> None:
    """`omniguide --help` exits 0 naming the bench subcommand; `bench --help` names its target."""
    done = omniguide("--help")
    assert done.returncode == 0, done.stderr
    assert "bench" in done.stdout
    assert "usage: omniguide" in done.stdout
    done = omniguide("bench", "--help")
    assert done.returncode == 0, done.stderr
    assert "guidance" in done.stdout and "--json" in done.stdout and "--overwrite" in done.stdout


def test_console_script_runs_the_same_cli() -> None:
    """The installed `omniguide` console script answers --help with the same subcommands."""
    script = shutil.which("omniguide")
    if script is None:
        if os.environ.get("CI"):  # CI installs the project: a missing script is a defect there
            pytest.fail("CI installed the project, yet there is no omniguide console script")
        pytest.skip("the omniguide console script is not installed in this environment")
    done = subprocess.run([script, "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert done.stdout == omniguide("--help").stdout


def console(*args: str) -> subprocess.CompletedProcess[str]:
    """The installed `omniguide` script, or the same entry point through the interpreter."""
    script = shutil.which("omniguide")
    command = [script] if script else [sys.executable, "-m", "studio.cli"]
    return subprocess.run([*command, *args], capture_output=True, text=True, timeout=120)


def test_version_prints_the_package_version_and_no_banner() -> None:
    from importlib.metadata import version

    done = console("--version")
    assert done.returncode == 0, done.stderr
    assert done.stdout == f"omniguide {version('omniguide')}\n"
    assert "pybullet build time" not in done.stdout + done.stderr


@pytest.mark.parametrize("option", ["--version", "--help"])
def test_version_and_help_build_the_parser_without_torch(option: str) -> None:
    """The whole parser (eval's arguments included) imports no torch, energies, viser or open3d:
    `omniguide --version` took 5.2 s when building it imported eval's runner."""
    code = (
        "import sys\nfrom studio.cli import main\n"
        f"try:\n    main([{option!r}])\nexcept SystemExit:\n    pass\n"
        "heavy = ('torch', 'energies', 'viser', 'open3d', 'studio.eval.command')\n"
        "print(sorted(m for m in heavy if m in sys.modules))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.splitlines()[-1] == "[]"


def test_eval_help_explains_every_condition_and_experiment_with_defaults() -> None:
    """`omniguide eval --help` names and explains each condition and experiment, shows the
    defaults and the user data directory, and pybullet (imported by eval) prints no banner."""
    from studio.eval.arguments import CONDITION_HELP, EXPERIMENT_HELP
    from studio.eval.conditions import CONDITIONS
    from studio.eval.experiments import EXPERIMENTS

    assert set(CONDITION_HELP) == set(CONDITIONS) and set(EXPERIMENT_HELP) == set(EXPERIMENTS)
    done = console("eval", "--help")
    assert done.returncode == 0, done.stderr
    text = " ".join(done.stdout.split())  # argparse wraps lines
    for name in CONDITIONS:
        assert f"{name} {' '.join(CONDITION_HELP[name].split())}" in text, name
    for e in EXPERIMENTS.values():
        assert f"{e.number} {e.name} {' '.join(EXPERIMENT_HELP[e.name].split())}" in text, e.name
        assert f"tasks: {', '.join(e.tasks)}; config: {e.config}" in text
        for task, config, modes_config in e.task_configs:
            assert f"{task}: {config} (a mode-conditioned --policy: {modes_config})" in text
    assert "episodes per condition (default: 50)" in text
    assert "first scene seed (default: 0)" in text and "(default: None)" not in text
    assert "OMNIGUIDE_HOME" in text
    assert "pybullet build time" not in done.stdout + done.stderr


def test_no_subcommand_is_a_usage_error() -> None:
    """Without a subcommand argparse exits 2 with a usage message."""
    done = omniguide()
    assert done.returncode == 2
    assert "usage: omniguide" in done.stderr


def test_repeats_below_one_is_refused() -> None:
    """`--repeats 0` exits 2 before measuring anything."""
    done = omniguide("bench", "guidance", "--repeats", "0")
    assert done.returncode == 2
    assert "--repeats must be >= 1" in done.stderr


def test_bench_on_cuda_without_a_cuda_device_says_so() -> None:
    import torch

    if torch.cuda.is_available():
        pytest.skip("this machine has a CUDA device")
    done = omniguide("bench", "guidance", "--device", "cuda", "--repeats", "1")
    assert done.returncode == 2
    assert "no CUDA device" in done.stderr


@pytest.mark.slow  # the whole guidance bench, once for the module
def test_bench_writes_the_documented_report(
    bench_report: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    """The bench exits 0, and its JSON holds the documented setting, a positive finite median for
    every measurement, and the targets with their medians."""
    done, path = bench_report
    assert done.returncode == 0, done.stderr
    assert f"wrote {path}" in done.stdout
    report: dict[str, Any] = json.loads(path.read_text())
    assert {k: report["setting"][k] for k in SETTING} == SETTING
    for name in TIMED:
        median = report["results"][name]["median_ms"]
        assert isinstance(median, float) and math.isfinite(median) and median > 0, (name, median)
        assert report["results"][name]["repeats"] >= 1
    assert set(report["targets"]) >= {
        "guidance_step_overhead",
        "guided_chunk_identity",
        "field_build_2cm",
    }
    for name, target in report["targets"].items():
        assert target["median_ms"] == report["results"][name]["median_ms"]
        assert target["target_ms"] > 0
        assert target["met"] == (target["median_ms"] <= target["target_ms"])
    # the ratios, measured in this one run, and the fused step's agreement with autograd
    assert set(report["ratio_targets"]) == {"step_eager_over_fused", "guided_fused_over_unguided"}
    results = report["results"]
    # the C loops' threads, and their step on one thread beside it where there are several
    threads = report["machine"]["c_loop_threads"]
    assert threads >= 0
    assert ("guidance_step_fused_one_thread" in results) == (threads > 1)
    step = (
        results["guidance_step_overhead"]["median_ms"] / results["guidance_step_fused"]["median_ms"]
    )
    assert report["ratios"]["step_eager_over_fused"] == pytest.approx(step)
    accuracy = report["accuracy"]
    assert accuracy["step_gradient_max_abs_diff"] <= 1e-6 * max(
        1.0, accuracy["step_gradient_max_abs"]
    )
    assert accuracy["chunk_max_abs_diff"] < 1e-4


@pytest.mark.slow  # the same bench run
def test_bench_prints_the_figures(
    bench_report: tuple[subprocess.CompletedProcess[str], Path],
) -> None:
    """The bench prints a table naming every measurement (a benchmark is a command that prints)."""
    done, _ = bench_report
    for name in TIMED:
        assert name in done.stdout


def test_bench_refuses_to_overwrite_an_existing_json(tmp_path: Path) -> None:
    """An existing --json file is left unchanged and the command exits non-zero without
    --overwrite (with it, the file is replaced: the bench_report fixture's run)."""
    path = tmp_path / "guidance.json"
    path.write_text("keep me\n")
    done = omniguide("bench", "guidance", "--repeats", "1", "--json", str(path))
    assert done.returncode != 0
    assert "exists" in done.stderr
    assert path.read_text() == "keep me\n"


def test_help_lists_train_and_capture() -> None:
    done = omniguide("--help")
    assert done.returncode == 0
    for command in ("bench", "train", "capture"):
        assert command in done.stdout


@pytest.mark.slow  # three CLI runs, one a full capture (.ci/run's wheel check captures too)
def test_capture_writes_a_cloud_and_refuses_to_overwrite(tmp_path: Path) -> None:
    """`omniguide capture` writes the fused cloud as .ply with the count it prints; a second run
    onto the same file fails without touching it."""
    from studio.perception.ply import read_ply

    out = tmp_path / "tabletop.ply"
    done = omniguide("capture", "--scene", "tabletop", "--seed", "0", "--out", str(out))
    assert done.returncode == 0, done.stderr
    assert "pybullet build time" not in done.stdout + done.stderr
    cloud = read_ply(out)
    assert f"wrote {len(cloud.points)} points" in done.stdout and len(cloud.points) > 1000
    before = out.read_bytes()
    again = omniguide("capture", "--scene", "tabletop", "--out", str(out))
    assert again.returncode != 0 and "exists" in again.stderr
    assert out.read_bytes() == before
    bad = omniguide("capture", "--scene", "no_such_scene", "--out", str(tmp_path / "x.ply"))
    assert bad.returncode != 0 and "no_such_scene" in bad.stderr


@pytest.mark.parametrize(
    ("flags", "checkpoint"),
    [((), "base_policy.pt"), (("--recipe", "unconditioned"), "unconditioned.pt")],
)
def test_train_recipes_are_the_shipped_checkpoints_training(flags, checkpoint) -> None:
    """No flags give the settings and demonstrations the bundled checkpoint records it was
    trained with; --recipe unconditioned those of the MLP kept for the ablation (a checkpoint
    older than a setting does not record it: that setting was off)."""
    from studio.cli import build_parser
    from studio.commands.train import demonstration_mix, recipe_settings
    from studio.policies.checkpoint import BUNDLED, checkpoint_meta

    args = build_parser().parse_args(["train", *flags])
    settings = recipe_settings(args.recipe, styles=args.styles, reach=args.reach)
    meta = checkpoint_meta(BUNDLED.with_name(checkpoint))
    for key in ("styles", "modes", "target_first", "yaw_target", "keep_first_mode"):
        assert settings[key] is meta.get(key, False), key
    assert settings["iterations"] == meta["iterations"]
    assert demonstration_mix(settings["reach"], settings["support"]) == meta["mix"]
    assert (args.grasp_faces, args.architecture) == ("all", "mlp")


def test_a_train_flag_replaces_one_setting_of_its_recipe() -> None:
    from studio.cli import build_parser
    from studio.commands.train import RECIPES, recipe_settings

    parse = build_parser().parse_args
    given = parse(["train", "--no-yaw-target", "--support", "5", "--iterations", "7"])
    settings = recipe_settings(
        given.recipe, yaw_target=given.yaw_target, support=given.support, iterations=7
    )
    assert settings == {**RECIPES["default"], "yaw_target": False, "support": 5, "iterations": 7}
    assert parse(["train", "--grasp-faces", "nearest"]).grasp_faces == "nearest"
    with pytest.raises(ValueError, match="--recipe must be one of default, unconditioned"):
        recipe_settings("bigger")


def test_train_refuses_a_negative_support_and_a_mode_rule_without_modes(tmp_path: Path) -> None:
    from studio.commands.train import main

    with pytest.raises(ValueError, match="--support takes a count"):
        main(str(tmp_path / "p.pt"), 0, 1, 1.0, 1, False, support=-1)
    with pytest.raises(ValueError, match="--keep-first-mode needs --modes"):
        main(str(tmp_path / "p.pt"), 0, 1, 1.0, 1, False, keep_first_mode=True)
    assert not (tmp_path / "p.pt").exists()


@pytest.mark.slow  # a CLI training run
def test_train_writes_a_loadable_checkpoint_that_records_its_data(tmp_path: Path) -> None:
    """A tiny real run of the default recipe (one demonstration per scene, 100 iterations): the
    checkpoint loads with its mode head, its remaining-turn input and its first-mode rule,
    samples finite chunks for a mode and names the demonstrations it came from."""
    import torch

    from studio.policies.checkpoint import checkpoint_meta, load_policy

    out = tmp_path / "policy.pt"
    args = ["train", "--out", str(out), "--scale", "0.001", "--iterations", "100"]
    command = [
        sys.executable,
        "-m",
        "studio.cli",
        *args,
        "--workers",
        "1",
        "--grasp-faces",
        "nearest",
    ]
    done = subprocess.run(command, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    meta = checkpoint_meta(out)
    assert meta["styles"] is True and meta["grasp_faces"] == "nearest" and meta["modes"] is True
    assert meta["yaw_target"] is True and meta["target_first"] is True
    tasks = ("single_pick", "multi_choice", "drawer", "reach:single_pick", "family_support")
    assert meta["mix"] == dict.fromkeys(tasks, 1)
    assert meta["iterations"] == 100 and meta["chunks"] > 0
    policy = load_policy(out)
    assert policy.conditioned and policy.yaw_target and policy.keeps_first_mode
    context = policy.prepare(torch.zeros(policy.observation_mean.shape[0]), (0, 1))
    chunk = policy.velocity(torch.zeros(1, 16, 8), torch.zeros(1), context)
    assert torch.isfinite(chunk).all()
