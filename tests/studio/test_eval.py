"""The evaluation suite: conditions, baselines, the runner (processes and Ray) and the command."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from energies import JointPositionDecoder
from energies.config import CollisionTerm, GuidanceConfig, load
from studio.cli import main
from studio.control.planner import GuidedPlanner
from studio.control.rollout import robot_model
from studio.eval.conditions import CONDITIONS, condition_config, make_planner
from studio.eval.demodiffusion import DemoDiffusion, resample
from studio.eval.experiments import (
    CONFIG_DIR,
    EXPERIMENTS,
    default_config_name,
    experiment_config,
    recording_path,
)
from studio.eval.recordings import human_drawer_path
from studio.eval.runner import Trial, run_trial, run_trials, summarise
from studio.paths import recordings_dir, scenes_dir
from studio.policies.checkpoint import BUNDLED, UNCONDITIONED, load_policy
from studio.policies.observation import observe
from studio.sim.scene import load_named
from studio.sim.world import CONTROL_HZ, World
from studio.wrist.path import load as load_wrist_path


@pytest.fixture(scope="module")
def policy():
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield load_policy()
    torch.set_num_threads(threads)


def test_condition_switches_and_terms():
    config = load(CONFIG_DIR / "composition.json")
    kinds = {t.kind for t in config.terms}
    assert kinds == {"collision", "support", "attractor", "orientation"}
    switches = {
        c: (
            condition_config(config, c).sampler.init_selection,
            condition_config(config, c).sampler.denoise_guidance,
        )
        for c in ("init", "denoise", "full")
    }
    assert switches == {"init": (True, False), "denoise": (False, True), "full": (True, True)}
    # lookahead is full with the noise look-ahead; the other conditions keep the config's (off)
    lookahead = condition_config(config, "lookahead")
    assert lookahead.sampler == replace(condition_config(config, "full").sampler,
                                        init_lookahead=True)  # fmt: skip
    assert lookahead.terms == config.terms
    assert not any(condition_config(config, c).sampler.init_lookahead for c in ("init", "full"))
    assert {t.kind for t in condition_config(config, "semantic").terms} == {
        "attractor",
        "orientation",
    }
    # The support plane is a safety term: it goes with collision, not with the semantic terms.
    assert {t.kind for t in condition_config(config, "collision").terms} == {
        "collision",
        "support",
    }
    assert {t.kind for t in condition_config(config, "semantic+collision").terms} == kinds
    with pytest.raises(ValueError, match="unknown condition"):
        make_planner("magic", None, config, None, 8)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="wrist path"):
        make_planner("demodiffusion", None, config, None, 8)  # type: ignore[arg-type]


def test_every_experiment_has_a_valid_config_and_known_conditions():
    assert sorted(e.number for e in EXPERIMENTS.values()) == list(range(1, 9))
    for e in EXPERIMENTS.values():
        assert isinstance(experiment_config(e), GuidanceConfig)
        assert set(e.conditions) <= set(CONDITIONS)
    sweep = EXPERIMENTS["sensitivity"].sweep
    assert len(sweep) >= 7 and sweep[-1] / sweep[0] >= 1e3  # a log range, two points a decade


def test_a_mode_conditioned_policy_takes_the_configs_calibrated_for_it(tmp_path, capsys):
    """`omniguide eval` with a mode checkpoint (the bundled one) and no --guidance runs the
    configs the mode checkpoints' rows were measured with; the unconditioned MLP the others."""
    modes = {e.name: e.modes_config for e in EXPERIMENTS.values()}
    assert modes == {
        "collision": "collision_narrow.json",
        "semantic": "semantic_modes.json",
        "composition": "composition_modes.json",
        "sensitivity": "collision_narrow.json",
        "imitation": "imitation_modes.json",
        "reactivity": "collision_narrow.json",
        "latency": "collision_narrow.json",
        "families": "families_modes.json",
    }
    unconditioned = {e.name: e.config for e in EXPERIMENTS.values()}
    assert unconditioned == {
        **modes,
        "families": "collision_narrow.json",
        "semantic": "semantic.json",
        "composition": "composition.json",
        "imitation": "imitation.json",
        "reactivity": "collision.json",
    }
    for e in EXPERIMENTS.values():
        assert isinstance(experiment_config(e, conditioned=True), GuidanceConfig)
    assert default_config_name("no_harm") == "collision_narrow.json"
    assert default_config_name("dynamic") == "collision.json"
    assert default_config_name("no_harm", conditioned=True) == "collision_narrow.json"
    # the families' config, with the attractor scoring the choices for a mode policy
    assert default_config_name("single_pick", conditioned=True) == "families_modes.json"
    assert default_config_name("single_pick") == "collision_narrow.json"
    # the family whose instruction names one of several cubes adds the attractor for the
    # unconditioned policy; for the mode policies it steers there, and only scores elsewhere
    assert default_config_name("family_choice") == "composition_narrow.json"
    assert default_config_name("family_choice", conditioned=True) == "composition_modes.json"
    assert default_config_name("family_clutter") == "collision_narrow.json"
    assert default_config_name("family_clutter", conditioned=True) == "families_modes.json"
    # a scene no experiment names whose instruction names one of two cubes is configured as
    # that family, for either kind of policy
    assert default_config_name("tabletop") == "composition_narrow.json"
    assert default_config_name("tabletop", conditioned=True) == "composition_modes.json"
    checkpoint = BUNDLED.with_name("modes_mlp.pt")
    own = tmp_path / "mine.json"
    own.write_text((CONFIG_DIR / "semantic.json").read_text())
    # the bundled policy is mode-conditioned; the unconditioned MLP takes the experiment's own
    runs = [([], "semantic_modes.json"), (["--policy", str(UNCONDITIONED)], "semantic.json")]
    runs.append((["--policy", str(checkpoint), "--guidance", str(own)], str(own)))
    for k, (extra, expected) in enumerate(runs):
        out = tmp_path / f"run{k}"
        argv = ["eval", "--task", "multi_choice", "--condition", "base", "--trials", "1"]
        argv += ["--workers", "1"]
        assert main([*argv, *extra, "--out", str(out)]) == 0
        report = json.loads((out / "results.json").read_text())
        assert report["guidance_file"].endswith(expected)
        source = own if expected == str(own) else CONFIG_DIR / expected
        assert report["guidance"] == load(source).to_json()
        assert f"guidance config: {report['guidance_file']}" in capsys.readouterr().out


def test_a_users_scene_is_configured_by_how_many_cubes_its_instruction_chooses_from(
    tmp_path, monkeypatch
):
    monkeypatch.setenv("OMNIGUIDE_HOME", str(tmp_path))  # the user's scenes folder
    (tmp_path / "scenes").mkdir()
    several = json.loads(shipped_scene_text("multi_choice"))
    several["name"] = "my_three_cubes"
    (tmp_path / "scenes" / "my_three_cubes.json").write_text(json.dumps(several))
    one = json.loads(shipped_scene_text("single_pick"))
    one["name"] = "my_one_cube"
    (tmp_path / "scenes" / "my_one_cube.json").write_text(json.dumps(one))
    family = json.loads(shipped_scene_text("family_choice"))  # its cubes are drawn per seed
    family["name"] = "my_cube_family"
    (tmp_path / "scenes" / "my_cube_family.json").write_text(json.dumps(family))
    assert default_config_name("my_three_cubes") == "composition_narrow.json"
    assert default_config_name("my_cube_family") == "composition_narrow.json"
    assert default_config_name("my_one_cube") == "collision_narrow.json"
    assert default_config_name("my_three_cubes", conditioned=True) == "composition_modes.json"
    assert default_config_name("my_cube_family", conditioned=True) == "composition_modes.json"
    assert default_config_name("my_one_cube", conditioned=True) == "families_modes.json"


def shipped_scene_text(name: str) -> str:
    return (scenes_dir() / f"{name}.json").read_text()


def test_shipped_recordings_are_the_mismatched_human_paths():
    for drawer in ("top", "bottom"):
        shipped = load_wrist_path(recordings_dir() / f"drawer_{drawer}.json")
        fresh = human_drawer_path(drawer)
        assert np.allclose(shipped.positions, fresh.positions)
        assert np.allclose(shipped.timestamps, fresh.timestamps)
        # slower or faster than the robot's 10 Hz demonstrations, and not on the grasp point
        assert shipped.timestamps is not None
        assert abs(shipped.timestamps[-1] - 7.2) > 0.5
    assert recording_path("drawer", "top") == recordings_dir() / "drawer_top.json"
    assert recording_path("multi_choice", None) is None


def test_demodiffusion_retargets_the_wrist_path_and_round_trips_it(policy):
    scene = load_named("drawer", 3)
    path = load_wrist_path(recording_path("drawer", scene.task.drawer))
    with World(scene) as world:
        planner = DemoDiffusion(policy, path, steps=10, start_tau=1.0)  # τ₀ = 1: no noise
        context = policy.prepare(observe(world))
        plan = planner.plan(world, context, None, torch.Generator().manual_seed(0))
        anchor = world.object_position("cabinet")
    points, _ = resample(path, path.placed(anchor), CONTROL_HZ)
    joints = planner.joints
    assert joints is not None and len(joints) == len(points)
    robot = robot_model(scene)
    reached = robot.forward(torch.tensor(joints, dtype=torch.float32)).ee_pos.numpy()
    assert np.percentile(np.linalg.norm(reached - points, axis=1), 90) < 0.01
    # with nothing noised, the chunk is the retargeted demo itself (normalisation round trip)
    assert np.allclose(plan.actions[:, :7], joints[:16], atol=1e-4)


def test_guided_planner_advances_along_the_demo(policy):
    scene = load_named("drawer", 0)
    path = load_wrist_path(recording_path("drawer", scene.task.drawer))
    config = condition_config(load(CONFIG_DIR / "imitation.json"), "full")
    planner = GuidedPlanner(policy, config, path)
    with World(scene) as world:
        context = policy.prepare(observe(world))
        decoder = JointPositionDecoder(robot_model(scene), policy.unnormalizer(context))
        plan = planner.plan(world, context, decoder, torch.Generator().manual_seed(0))
        for action in plan.actions[:8]:
            world.apply(action)
        planner.executed(world, plan.actions[:8])
    assert 0 < planner.progress < len(path.positions)
    assert {"field", "policy", "guidance"} <= set(plan.timings)
    assert "perception" not in plan.timings  # a demo path alone needs no camera


def test_trials_are_deterministic_and_summarised(policy):
    config = experiment_config(EXPERIMENTS["collision"]).to_json()
    trials = [Trial("clutter_pick", c, 5, config) for c in ("base", "full")]
    first = run_trials(trials, workers=1)
    again = run_trial(trials[1])
    assert first[1]["steps"] == again["steps"] and first[1]["safe"] == again["safe"]
    assert first[1]["contacts"] == again["contacts"]
    rows = summarise(first + [again])
    full = next(r for r in rows if r["condition"] == "full")
    assert full["trials"] == 2
    low, high = full["safe"]["ci95"]
    assert low <= full["safe"]["rate"] <= high
    assert full["latency_ms"]["perception"] > 0 and full["latency_ms"]["field"] > 0


FORK_AFTER_THE_PARENT_RAN = """
import torch
from studio.eval.experiments import EXPERIMENTS, experiment_config
from studio.eval.runner import Trial, run_trial, run_trials

config = experiment_config(EXPERIMENTS["collision"]).to_json()
trials = [Trial("single_pick", "full", seed, config) for seed in (0, 1)]
run_trial(trials[0])  # the parent's policy cache, as a run with one worker leaves it
torch.set_num_threads(2)
x = torch.randn(512, 512)
for _ in range(5):
    (x @ x).sum()  # the parent's thread pool in use before the fork
episodes = run_trials(trials, workers=2)
print(sorted(e["seed"] for e in episodes), [e.get("error") for e in episodes])
"""


def test_workers_forked_after_the_parent_used_its_threads_finish():
    """A forked worker must not hang in its first parallel op when the parent process already
    ran trials and used torch's thread pool (a test run or a notebook before an eval)."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, "-c", FORK_AFTER_THE_PARENT_RAN],
        capture_output=True, text=True, timeout=240,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.strip().endswith("[0, 1] [None, None]"), done.stdout


@pytest.mark.slow  # starting a local ray instance takes most of it
def test_two_trials_through_a_local_ray_instance(policy):
    ray = pytest.importorskip("ray")
    config = experiment_config(EXPERIMENTS["semantic"]).to_json()
    trials = [Trial("multi_choice", "full", s, config) for s in (0, 1)]
    try:
        remote = run_trials(trials, ray_address="local")
    finally:
        ray.shutdown()
    local = run_trials(trials, workers=1)
    for a, b in zip(remote, local, strict=True):
        assert (a["seed"], a["success"], a["safe"], a["steps"]) == (
            b["seed"],
            b["success"],
            b["safe"],
            b["steps"],
        )


# The experiments of many episodes (tasks × conditions × 2) are slow; the small ones keep the
# command's files and their agreement in the fast tier.
LONG_EXPERIMENTS = {"collision", "composition", "families", "imitation", "sensitivity"}


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(name, marks=pytest.mark.slow) if name in LONG_EXPERIMENTS else name
        for name in sorted(EXPERIMENTS)
    ],
)
def test_every_experiment_runs_with_two_trials(tmp_path, name):
    """What .ci/run runs: each experiment's command with two trials, its files and their
    agreement."""
    out = tmp_path / name
    argv = ["eval", "--experiment", name, "--trials", "2", "--seed", "0", "--out", str(out)]
    assert main(argv) == 0
    report = json.loads((out / "results.json").read_text())
    e = EXPERIMENTS[name]
    labels = max(1, len(e.sweep))
    assert len(report["rows"]) == len(e.tasks) * len(e.conditions) * labels
    assert len(report["episodes"]) == 2 * len(report["rows"])
    for row in report["rows"]:
        mine = [
            x
            for x in report["episodes"]
            if (x["task"], x["condition"], x["label"])
            == (row["task"], row["condition"], row["label"])
        ]
        assert row["success"]["count"] == sum(x["success"] for x in mine)
        assert row["safe"]["count"] == sum(x["safe"] for x in mine)
        assert row["safe_success"]["count"] == sum(x["success"] and x["safe"] for x in mine)
    # a table row per row, and for a drawer task a second table with a row per drawer
    drawers = sum(len(r.get("by_drawer", {})) for r in report["rows"])
    tables = len(report["rows"]) + 2 + (drawers + 2 if drawers else 0)
    assert (out / "results.md").read_text().count("\n|") == tables
    # each task ran its own config where the experiment names one, and the report says which
    conditioned = load_policy().conditioned  # the bundled policy runs
    own = {
        t: e.config_name(conditioned, t)
        for t in e.tasks
        if e.config_name(conditioned, t) != e.config_name(conditioned)
    }
    assert report["task_guidance"] == {t: str(CONFIG_DIR / name) for t, name in own.items()}
    assert (out / "rates.png").stat().st_size > 1000
    assert (out / "sensitivity.png").exists() == bool(e.sweep)
    assert main(argv) == 1  # refuses to overwrite the results


def test_each_task_of_an_experiment_runs_its_own_config():
    """An experiment's trials carry, task by task, the config its table names for that task."""
    from argparse import Namespace

    from studio.eval.command import _trials

    e = EXPERIMENTS["families"]
    configs = {t: experiment_config(e, task=t) for t in e.tasks}
    assert configs["family_choice"] != configs["family_clutter"]
    args = Namespace(seed=3, trials=2, policy=None, device="cpu")
    trials = _trials(configs, ("base", "full"), args)
    assert len(trials) == len(e.tasks) * 2 * 2
    for trial in trials:
        assert trial.config == configs[trial.task].to_json()
    assert sorted({t.seed for t in trials}) == [3, 4]


def test_eval_rejects_bad_arguments(tmp_path, capsys):
    assert main(["eval", "--task", "nowhere", "--out", str(tmp_path)]) == 1
    assert "no scene" in capsys.readouterr().err
    assert main(["eval", "--task", "drawer", "--trials", "0", "--out", str(tmp_path)]) == 1
    bad = tmp_path / "bad.json"
    bad.write_text('{"format": "omniguide.guidance", "version": 9}')
    assert main(["eval", "--task", "drawer", "--guidance", str(bad), "--out", str(tmp_path)]) == 1
    assert "version" in capsys.readouterr().err


def test_trace_of_one_episode(tmp_path, capsys):
    argv = ["eval", "--task", "clutter_pick", "--condition", "full", "--trace", "0"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    trace = json.loads((tmp_path / "trace.json").read_text())
    episode, replans = trace["episode"], trace["replans"]
    assert len(replans) == episode["replans"] > 0
    assert [r["step"] for r in replans] == list(range(0, 8 * len(replans), 8))
    config = load(CONFIG_DIR / default_config_name("clutter_pick"))  # what the trace ran
    collision = config.terms[0]
    assert isinstance(collision, CollisionTerm) and config.sampler.clip_scope == "waypoint"
    # Per term and per waypoint: each term adds at most λ_i·α on each of the 16 action rows.
    bound = sum(t.weight for t in config.terms) * config.sampler.clip * 16**0.5
    barriers = [g.barrier for g in collision.groups] + [collision.barrier]
    guided = [r for r in replans if not r["frozen"]]
    assert guided, "every re-plan was frozen"
    for r in guided:
        assert len(r["step_gradient_norms"]) == config.sampler.steps
        assert max(r["step_gradient_norms"]) <= bound * (1 + 1e-5)
        assert len(r["min_clearance_per_waypoint"]) == 16 and len(r["init_energies"]) == 8
        # every planned sphere beyond the largest barrier: no collision energy; energy 0: every
        # sphere beyond at least the smallest one
        clearance = min(r["min_clearance_per_waypoint"])
        if clearance >= max(barriers) + 1e-4:
            assert r["term_energies"]["collision"] == 0.0
        if r["term_energies"]["collision"] == 0.0:
            assert clearance >= min(barriers) - 1e-4
    printed = capsys.readouterr().out
    assert all(f"contact at step {c['step']}" in printed for c in episode["contacts"])
    assert main([*argv, "--out", str(tmp_path)]) == 1  # no silent overwrite
    assert main(["eval", "--task", "clutter_pick", "--condition", "base", "--trace", "0",
                 "--out", str(tmp_path / "b")]) == 1  # fmt: skip


def test_trace_shows_frozen_replans(capsys):
    """A re-plan in the freeze zone has no energies; the printout names it instead of failing."""
    from studio.eval.trace import show

    guided = {"step": 0, "ee": [0.4, 0.0, 0.3], "energy": 1.5, "term_energies": {"collision": 1.5},
              "step_gradient_norms": [0.2], "min_clearance_per_waypoint": [0.05] * 16,
              "mode": [0, 2]}  # fmt: skip
    episode = {"seed": 3, "success": True, "safe": True, "achieved": "red_cube", "steps": 16,
               "contacts": []}  # fmt: skip
    trace = {"task": "clutter_pick", "condition": "full", "episode": episode,
             "replans": [guided, {"step": 8, "frozen": True}]}  # fmt: skip
    show(trace)
    printed = capsys.readouterr().out
    assert "   8  frozen" in printed and "collision 1.5" in printed and "mode (0, 2)" in printed
