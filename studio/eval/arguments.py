"""`omniguide eval`'s arguments and its help, importing nothing heavy (no torch, no pybullet), so
that `omniguide --version` and `--help` build the whole parser in a fraction of a second."""

from __future__ import annotations

import argparse
from pathlib import Path

from studio.eval.condition_names import CONDITIONS
from studio.eval.experiments import EXPERIMENTS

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
        for task, config, modes_config in e.task_configs:
            lines.append(f"{indent}{task}: {config} (a mode-conditioned --policy: {modes_config})")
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
        "the task, else the families experiment's; for a mode-conditioned policy, the bundled "
        "one among them, the config calibrated for it)",
    )
    parser.add_argument(
        "--policy",
        metavar="CHECKPOINT",
        help="default: the bundled one (mode-conditioned; unconditioned.pt is the plain MLP)",
    )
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
