"""`omniguide eval`: one experiment, or one task under chosen conditions, in closed loop."""

from __future__ import annotations

import argparse
import json
import shlex
from dataclasses import replace
from pathlib import Path
from typing import Any

from energies.config import CollisionTerm, GuidanceConfig, load
from energies.files import write_atomically
from studio import paths
from studio.eval.conditions import CONDITIONS
from studio.eval.experiments import CONFIG_DIR, EXPERIMENTS, default_config_name
from studio.eval.recordings import human_drawer_path, recording_name
from studio.eval.report import JOURNAL, check_out_dir, write_report
from studio.eval.runner import Progress, Trial, read_journal, run_trials, summarise
from studio.policies.checkpoint import load_policy
from studio.scene import shipped_scenes
from studio.wrist_path import save as save_wrist_path

# What `omniguide eval --help` says of each condition and experiment (a test keeps them complete).
CONDITION_HELP = {
    "base": "the base policy, unguided",
    "init": "initial-noise selection only (N candidates, the lowest-energy one denoised)",
    "denoise": "denoising guidance only (every Euler step bent by the energy gradients)",
    "full": "initial-noise selection and denoising guidance",
    "lookahead": "full, the candidates denoised fully and rolled out in imagination",
    "semantic": "full with only the semantic terms (attractor, approach orientation)",
    "collision": "full with only the collision terms (collision, support plane)",
    "semantic+collision": "full with the semantic and the collision terms",
    "posthoc": "the base chunk optimised afterwards, cuRobo-style (MPPI, then L-BFGS)",
    "demodiffusion": "the wrist path retargeted by IK, noised to an intermediate time, denoised",
}
EXPERIMENT_HELP = {
    "collision": "obstacle avoidance in clutter and under a shelf; no_harm: success kept",
    "semantic": "the instructed one of three cubes",
    "composition": "semantic and collision terms alone and together, in clutter",
    "sensitivity": "safety and success against the collision weight",
    "imitation": "the instructed drawer, following a human wrist path",
    "reactivity": "an obstacle that appears during the episode",
    "latency": "time per re-plan, unguided and guided",
    "families": "scene families: a new layout per seed, each solved by the careful expert",
}


def epilog() -> str:
    """The conditions and experiments, for `omniguide eval --help`."""
    lines = ["conditions (--condition, with --task):"]
    lines += [f"  {name:<20}{CONDITION_HELP.get(name, '')}" for name in CONDITIONS]
    lines += ["", "experiments (--experiment NAME; configs in studio/eval/configs):"]
    for e in sorted(EXPERIMENTS.values(), key=lambda e: e.number):
        indent = " " * 20
        lines.append(f"  {f'{e.number} {e.name}':<18}{EXPERIMENT_HELP.get(e.name, '')}")
        lines.append(f"{indent}tasks: {', '.join(e.tasks)}; config: {e.config}")
        lines.append(f"{indent}(a mode-conditioned --policy: {e.modes_config})")
        lines.append(f"{indent}conditions: {', '.join(e.conditions)}")
    lines += [
        "",
        "Results go to --out, default DATA_DIR/results/NAME",
        "(DATA_DIR: omniguide --data-dir, else $OMNIGUIDE_HOME, else ~/.omniguide).",
    ]
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    what = parser.add_mutually_exclusive_group(required=True)
    what.add_argument(
        "--experiment",
        choices=sorted(EXPERIMENTS, key=lambda k: EXPERIMENTS[k].number),
        help="one of the paper's experiments (listed below)",
    )
    what.add_argument("--task", help="a scene name: run it under --condition")
    what.add_argument(
        "--coverage",
        nargs="+",
        metavar="SCENE",
        help="support coverage: for each scene and each of --trials seeds, --samples base "
        "episodes; the fraction of seeds with at least one safe success",
    )
    what.add_argument(
        "--make-recordings",
        action="store_true",
        help="write the drawer experiment's wrist paths (into recordings/ of a checkout, "
        "else into DATA_DIR/recordings)",
    )
    parser.add_argument(
        "--condition",
        action="append",
        choices=CONDITIONS,
        metavar="CONDITION",
        help="with --task, one of the conditions below; repeat for several (default: base, full)",
    )
    parser.add_argument("--trials", type=int, default=50, help="episodes per condition")
    parser.add_argument(
        "--samples", type=int, default=16, help="with --coverage: base episodes per seed"
    )
    parser.add_argument("--seed", type=int, default=0, help="first scene seed")
    parser.add_argument("--workers", type=int, default=2, help="trial processes")
    parser.add_argument("--ray", metavar="ADDRESS", help="run trials on a Ray cluster ('local')")
    parser.add_argument("--out", type=Path, help="results folder (default DATA_DIR/results/NAME)")
    parser.add_argument(
        "--guidance",
        type=Path,
        metavar="FILE",
        help="a guidance config (default: the experiment's, or the first experiment's that runs "
        "the task; for a mode-conditioned --policy, the config calibrated for it)",
    )
    parser.add_argument("--policy", metavar="CHECKPOINT", help="default: the bundled one")
    parser.add_argument("--overwrite", action="store_true", help="replace earlier results")
    parser.add_argument(
        "--resume",
        action="store_true",
        help="continue a stopped run in --out: its finished episodes (episodes.jsonl) are kept",
    )
    parser.add_argument(
        "--device",
        choices=["cpu", "cuda"],
        default="cpu",
        help="where the policy, the distance field, the robot model and the sampler run "
        "(the simulator stays on the CPU)",
    )
    parser.add_argument(
        "--trace",
        type=int,
        metavar="SEED",
        help="with --task and one guided --condition: trace that one episode re-plan by re-plan",
    )


def _trials(
    tasks: tuple[str, ...],
    conditions: tuple[str, ...],
    config: GuidanceConfig,
    args: argparse.Namespace,
    sweep: tuple[float, ...] = (),
) -> list[Trial]:
    seeds = range(args.seed, args.seed + args.trials)
    configs: list[tuple[str, GuidanceConfig]] = [("", config)]
    if sweep:
        configs = [(f"{w:.3g}", _with_collision_weight(config, w)) for w in sweep]
    return [
        Trial(task, condition, seed, cfg.to_json(), label, args.policy, device=args.device)
        for task in tasks
        for condition in conditions
        for label, cfg in configs
        for seed in seeds
    ]


def _with_collision_weight(config: GuidanceConfig, weight: float) -> GuidanceConfig:
    terms = tuple(
        replace(t, weight=weight) if isinstance(t, CollisionTerm) else t for t in config.terms
    )
    if not any(isinstance(t, CollisionTerm) for t in terms):
        raise ValueError("the sensitivity sweep needs a collision term in the guidance config")
    return replace(config, terms=terms)


def make_recordings(overwrite: bool) -> int:
    # A checkout's recordings/ is the source of the shipped files; an install writes the user's.
    folder = paths.recordings_dir() if paths.checkout_root() else paths.user_folder("recordings")
    for drawer in ("top", "bottom"):
        path = folder / recording_name(drawer)
        save_wrist_path(human_drawer_path(drawer), path, overwrite)
        print(f"wrote {path}")
    return 0


def main(args: argparse.Namespace, argv: list[str]) -> int:
    if args.make_recordings:
        return make_recordings(args.overwrite)
    if args.trials < 1 or args.workers < 1:
        raise ValueError("--trials and --workers must be >= 1")
    command = "omniguide " + " ".join(shlex.quote(a) for a in argv)
    if args.coverage:
        from studio.eval import coverage

        unknown = [t for t in args.coverage if t not in shipped_scenes()]
        if unknown or args.samples < 1:
            raise ValueError(
                f"--coverage needs shipped scenes ({shipped_scenes()}), got {unknown}, "
                "and --samples >= 1"
            )
        out = args.out or paths.results_dir("coverage")
        seeds = range(args.seed, args.seed + args.trials)
        coverage.run(
            tuple(args.coverage), seeds, args.samples, out, args.workers, args.ray,
            args.policy, args.overwrite, command, args.device,
        )  # fmt: skip
        return 0
    sweep: tuple[float, ...] = ()
    # A mode-conditioned policy takes the configs calibrated for the mode checkpoints.
    modes = args.guidance is None and load_policy(args.policy).conditioned
    if args.experiment:
        experiment = EXPERIMENTS[args.experiment]
        if args.condition:
            raise ValueError("--condition goes with --task; an experiment has its own conditions")
        tasks, conditions = experiment.tasks, experiment.conditions
        source = args.guidance or CONFIG_DIR / experiment.config_name(modes)
        sweep = experiment.sweep
        title = f"Experiment {experiment.number}: {experiment.name}"
    else:
        if args.task not in shipped_scenes():
            raise ValueError(f"no scene {args.task!r}; shipped scenes are {shipped_scenes()}")
        tasks, conditions = (args.task,), tuple(args.condition or ("base", "full"))
        source = args.guidance or CONFIG_DIR / default_config_name(args.task, modes)
        title = f"{args.task}: {', '.join(conditions)}"
    config = load(source)
    print(f"guidance config: {source}")
    out = args.out or paths.results_dir(args.experiment or args.task)
    if args.trace is not None:
        if args.experiment or len(conditions) != 1:
            raise ValueError("--trace goes with --task and exactly one --condition")
        from studio.eval import trace

        return trace.main(
            tasks[0], conditions[0], args.trace, config, args.policy, out, args.overwrite,
            args.device,
        )  # fmt: skip
    journal = out / JOURNAL
    finished: list[dict[str, Any]] = []
    if args.resume:
        if not journal.exists():
            raise FileNotFoundError(f"{journal}: no stopped run to resume")
        finished = read_journal(journal)
        # Rewritten without the line the stop cut short, so the next lines start clean.
        text = "".join(json.dumps(e) + "\n" for e in finished)
        write_atomically(journal, text, overwrite=True)
    else:
        check_out_dir(out, args.overwrite)
        out.mkdir(parents=True, exist_ok=True)
        journal.unlink(missing_ok=True)
    trials = _trials(tasks, conditions, config, args, sweep)
    progress = Progress(len(trials))
    episodes = run_trials(trials, args.workers, args.ray, progress, journal, finished)
    seconds = progress.close()
    report: dict[str, Any] = {
        "title": title,
        "command": command,
        "trials": args.trials,
        "seed": args.seed,
        "seconds": seconds,
        # this run's own trials (a resumed run's earlier ones excluded) per wall-clock minute
        "trials_per_minute": 60.0 * (len(trials) - len(finished)) / max(seconds, 1e-9),
        "workers": 0 if args.ray else args.workers,
        "ray": args.ray,
        "device": args.device,
        "guidance_file": str(source),
        "guidance": config.to_json(),
        "sweep": list(sweep),
        "rows": summarise(episodes),
        "episodes": episodes,
    }
    for path in write_report(report, out, args.overwrite or args.resume):
        print(f"wrote {path}")
    print((out / "results.md").read_text())
    where = f"Ray at {args.ray}" if args.ray else f"{args.workers} workers"
    print(f"{report['trials_per_minute']:.1f} trials per minute ({where})")
    failed = [e for e in episodes if "error" in e]
    for e in failed:
        print(f"trial {e['task']}/{e['condition']} seed {e['seed']} failed: {e['error']}")
    return 1 if failed else 0
