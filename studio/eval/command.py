"""`omniguide eval`: one experiment, or one task under chosen conditions, in closed loop."""

from __future__ import annotations

import argparse
import json
import shlex
from dataclasses import replace
from typing import Any

from energies.config import CollisionTerm, GuidanceConfig, load
from energies.files import write_atomically
from studio import paths
from studio.configs import CONFIG_DIR, default_config_name
from studio.eval.experiments import EXPERIMENTS
from studio.eval.recordings import human_drawer_path, recording_name
from studio.eval.report import JOURNAL, check_out_dir, write_report
from studio.eval.runner import Progress, Trial, read_journal, run_trials, summarise
from studio.policies.checkpoint import load_policy
from studio.sim.scene import shipped_scenes
from studio.wrist.path import save as save_wrist_path


def _trials(
    configs: dict[str, GuidanceConfig],
    conditions: tuple[str, ...],
    args: argparse.Namespace,
    sweep: tuple[float, ...] = (),
) -> list[Trial]:
    """Every task (the keys of `configs`, each with its config) under every condition, sweep
    value and seed."""
    seeds = range(args.seed, args.seed + args.trials)
    trials = []
    for task, config in configs.items():
        labelled: list[tuple[str, GuidanceConfig]] = [("", config)]
        if sweep:
            labelled = [(f"{w:.3g}", _with_collision_weight(config, w)) for w in sweep]
        trials += [
            Trial(task, condition, seed, cfg.to_json(), label, args.policy, device=args.device)
            for condition in conditions
            for label, cfg in labelled
            for seed in seeds
        ]
    return trials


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
        sources = {t: args.guidance or CONFIG_DIR / experiment.config_name(modes, t) for t in tasks}
        sweep = experiment.sweep
        title = f"Experiment {experiment.number}: {experiment.name}"
    else:
        if args.task not in shipped_scenes():
            raise ValueError(f"no scene {args.task!r}; shipped scenes are {shipped_scenes()}")
        tasks, conditions = (args.task,), tuple(args.condition or ("base", "full"))
        source = args.guidance or CONFIG_DIR / default_config_name(args.task, modes)
        sources = {args.task: source}
        title = f"{args.task}: {', '.join(conditions)}"
    config = load(source)
    configs = {task: config if path == source else load(path) for task, path in sources.items()}
    print(f"guidance config: {source}")
    # A task that takes another config than the experiment's (Experiment.task_configs).
    task_guidance = {task: str(path) for task, path in sources.items() if path != source}
    for task, path in task_guidance.items():
        print(f"guidance config for {task}: {path}")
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
    trials = _trials(configs, conditions, args, sweep)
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
        "task_guidance": task_guidance,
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
