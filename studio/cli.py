"""The `omniguide` command line."""

from __future__ import annotations

import argparse
import os
import sys
from importlib import metadata
from pathlib import Path

from studio.paths import HOME_ENV


class HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Shows each option's default (unless it is unset or a switch) and keeps epilogs' lines."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        unset = action.default is None or action.default is False  # 0 is a default to show
        if unset or action.default == argparse.SUPPRESS or "default" in (action.help or ""):
            return action.help
        return super()._get_help_string(action)


def version() -> str:
    try:
        return metadata.version("omniguide")
    except metadata.PackageNotFoundError:  # run from a checkout that was never installed
        return "unknown (not installed)"


def cuda_available() -> bool:
    import torch  # here, not at the top: the other commands' start stays quick

    return torch.cuda.is_available()


def _bench(args: argparse.Namespace) -> int:
    if args.target == "guidance":
        from studio.bench import guidance

        return guidance.main(args.json, args.repeats, args.overwrite, args.device)
    if args.target == "replan":
        from studio.bench import replan

        return replan.main(args.json, args.repeats, args.overwrite, args.device)
    if args.target == "studio":
        from studio.bench import studio

        return studio.main(args.json, args.repeats, args.overwrite, args.browser)
    if args.target == "perception":
        from studio.bench import perception

        return perception.main(args.json, args.repeats, args.overwrite, args.scenes)
    if args.target == "families":
        from studio.bench import families

        return families.main(args.seeds, args.scenes, args.workers, args.json, args.overwrite)
    if args.target == "solvability":
        from studio.bench import solvability

        return solvability.main(args.seeds, args.json, args.overwrite)
    if args.target == "wrist-video":
        from studio.bench import wrist_video

        return wrist_video.main(args.json, args.overwrite)
    from studio.bench import policy

    return policy.main(args.trials, args.seed, args.json, args.overwrite, args.policy)


def _train(args: argparse.Namespace) -> int:
    from studio.commands import train as train_command

    # every setting a recipe holds is a flag of the same name; one left out is None
    given = {name: getattr(args, name) for name in train_command.RECIPES[args.recipe]}
    settings = train_command.recipe_settings(args.recipe, **given)
    return train_command.main(
        args.out,
        args.seed,
        scale=args.scale,
        workers=args.workers,
        overwrite=args.overwrite,
        architecture=args.architecture,
        grasp_faces=args.grasp_faces,
        **settings,
    )


def _capture(args: argparse.Namespace) -> int:
    from studio.perception.capture import capture

    count = capture(args.scene, args.seed, args.out, args.voxel, args.overwrite)
    print(f"wrote {count} points to {args.out}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from studio.eval import command

    return command.main(args, args.argv)


def _report(args: argparse.Namespace) -> int:
    from studio.commands import report as report_command

    return report_command.main(args.results, args.out, args.overwrite, args.check)


def _wrist_path(args: argparse.Namespace) -> int:
    from studio.commands import wrist_path as wrist_video_command

    return wrist_video_command.main(args)


def _studio(args: argparse.Namespace) -> int:
    from studio.app import command

    return command.main(
        args.host,
        args.port,
        args.scene,
        args.seed,
        args.cloud,
        args.policy,
        args.session,
        args.device,
    )


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="omniguide",
        description="Guidance fields for flow-matching robot policies.",
        formatter_class=HelpFormatter,
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    parser.add_argument(
        "--data-dir",
        type=Path,
        metavar="DIR",
        help=f"user data directory: studio session, saved wrist paths and configs, eval results "
        f"(default: ${HOME_ENV}, else ~/.omniguide)",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    bench = commands.add_parser(
        "bench",
        help="measure the cost of guidance (prints, writes JSON)",
        formatter_class=HelpFormatter,
    )
    bench.add_argument(
        "target",
        choices=[
            "guidance",
            "replan",
            "policy",
            "studio",
            "solvability",
            "families",
            "perception",
            "wrist-video",
        ],
        help="guidance: its cost per chunk; replan: a whole re-plan (perception, field, "
        "look-ahead, sampling) per shipped scene, unguided and as eval's `full` runs it; "
        "policy: the unguided base policy in closed loop; "
        "studio: slider change to scene update; solvability: the obstacle-aware scripted expert "
        "in each clutter scene, solved with >= 3 cm sphere clearance; families: each family seed's "
        "first draw the expert solves, recorded in the family file; perception: the ray-cast "
        "cameras against TinyRenderer (speed, fused clouds, colour-grounded target, re-plan); "
        "wrist-video: the drawer recordings filmed as marker videos and recovered by "
        "wrist-path into DATA_DIR/recordings (RMS against the recordings)",
    )
    bench.add_argument("--json", metavar="PATH", help="also write the figures to this JSON file")
    bench.add_argument(
        "--repeats", type=int, default=20, help="timed repeats per chunk (or re-plan) measurement"
    )
    bench.add_argument("--overwrite", action="store_true", help="replace an existing --json file")
    bench.add_argument(
        "--browser",
        action="store_true",
        help="studio: also time it in headless Chromium, key press to preview in the page",
    )
    bench.add_argument(
        "--device",
        choices=["cpu", "cuda"],
        default="cpu",
        help="guidance, replan: where the policy, the field and the sampler run",
    )
    bench.add_argument("--trials", type=int, default=50, help="policy: episodes per scene")
    bench.add_argument("--seed", type=int, default=0, help="policy: first scene seed")
    bench.add_argument("--policy", metavar="CHECKPOINT", help="policy: default the bundled one")
    bench.add_argument(
        "--seeds", default="0-99", help="solvability, families: scene seeds, FIRST-LAST or one seed"
    )
    bench.add_argument("--workers", type=int, default=2, help="families: expert processes")
    bench.add_argument(
        "--scenes",
        metavar="A,B",
        help="perception: comma-separated scene names (default: the eval's scenes); "
        "families: the families (default: all)",
    )
    bench.set_defaults(run=_bench)

    train = commands.add_parser(
        "train",
        help="generate demonstrations and train the base policy",
        description="With no flags, the bundled checkpoint's recipe (--recipe default): a "
        "mode-conditioned prior for every task. --recipe unconditioned: the plain MLP kept as "
        "unconditioned.pt. A flag given replaces that one setting of the recipe.",
        formatter_class=HelpFormatter,
    )
    train.add_argument(
        "--out",
        metavar="PATH",
        help="checkpoint to write (default: the bundled one in a checkout, from an install "
        "DATA_DIR/checkpoints/base_policy.pt)",
    )
    train.add_argument(
        "--recipe",
        choices=("default", "unconditioned"),
        default="default",
        help="the settings the flags below start from (studio.commands.train.RECIPES)",
    )
    train.add_argument("--seed", type=int, default=0, help="demonstration and training seed")
    train.add_argument(
        "--iterations",
        type=int,
        help="training iterations (default recipe: 30000; unconditioned 160000)",
    )
    train.add_argument("--scale", type=float, default=1.0, help="multiply the demonstration counts")
    train.add_argument("--workers", type=int, default=2, help="processes for the demonstrations")
    train.add_argument("--overwrite", action="store_true", help="replace an existing checkpoint")
    train.add_argument(
        "--architecture",
        choices=("mlp", "transformer"),
        default="mlp",
        help="the network: the bundled flow-matching MLP or the chunk transformer",
    )
    train.add_argument(
        "--styles",
        action=argparse.BooleanOptionalAction,
        help="draw an approach style per demonstration (studio.sim.expert.draw_style: transit "
        "height, via point, speed, hover, grasp face, drawer); off, one approach per task "
        "(default recipe: on; unconditioned: off)",
    )
    train.add_argument(
        "--grasp-faces",
        choices=("all", "nearest"),
        default="all",
        help="with --styles: grasp any of the cube's four equivalent faces, or only the one "
        "nearest the hand's yaw (what an MLP does not blend)",
    )
    train.add_argument(
        "--modes",
        action=argparse.BooleanOptionalAction,
        help="with --styles: condition the network on each episode's mode (the object and the "
        "grasp face; studio.policies.modes) (default recipe: on; unconditioned: off)",
    )
    train.add_argument(
        "--target-first",
        action=argparse.BooleanOptionalAction,
        help="with --modes: also move the mode's object into the observation's first place, so "
        "the network reads its target there in every task (studio.policies.observation."
        "target_first) (default recipe: on; unconditioned: off)",
    )
    train.add_argument(
        "--yaw-target",
        action=argparse.BooleanOptionalAction,
        help="with --modes: also give the network the hand's remaining turn to the mode's grasp "
        "yaw, computed from the observation (studio.policies.yaw_target) (default recipe: on; "
        "unconditioned: off)",
    )
    train.add_argument(
        "--reach",
        type=int,
        metavar="N",
        help="with --styles: N more demonstrations of a reach (single_pick's table, the hand "
        "held at the cube), every one from the front, the approach a target under a board "
        "needs (studio.policies.demos.REACH_MIX) (default recipe: 400; unconditioned: 0)",
    )
    train.add_argument(
        "--support",
        type=int,
        metavar="N",
        help="N more pick demonstrations on family_support's layouts (the cube on a platform, "
        "in a pen, beside posts, under a board), drawn from seeds no evaluation uses "
        "(studio.policies.demos.SUPPORT_MIX) (default recipe: 200; unconditioned: 0)",
    )
    train.add_argument(
        "--keep-first-mode",
        action=argparse.BooleanOptionalAction,
        help="with --modes: the look-ahead keeps its first guided choice of mode for the whole "
        "episode (studio.control.mode_choice.committed), recorded in the checkpoint "
        "(default recipe: on; unconditioned: off)",
    )
    train.set_defaults(run=_train)

    capture = commands.add_parser(
        "capture",
        help="render a scene's cameras and write its cloud",
        formatter_class=HelpFormatter,
    )
    capture.add_argument("--scene", required=True, help="a scene name (scenes/NAME.json)")
    capture.add_argument("--seed", type=int, default=0, help="the scene's seed")
    capture.add_argument(
        "--out", required=True, type=Path, metavar="FILE.ply", help="the cloud to write"
    )
    capture.add_argument("--voxel", type=float, default=0.01, help="down-sampling voxel (m)")
    capture.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    capture.set_defaults(run=_capture)

    studio = commands.add_parser(
        "studio", help="serve the guidance studio (Viser web app)", formatter_class=HelpFormatter
    )
    studio.add_argument("--host", default="127.0.0.1", help="bind address")
    studio.add_argument("--port", type=int, default=8080, help="port (0: any free one)")
    studio.add_argument(
        "--scene", help="a shipped scene name (default: the saved session's, else tabletop)"
    )
    studio.add_argument(
        "--seed", type=int, help="the scene's seed (default: the session's, else 0)"
    )
    studio.add_argument("--cloud", metavar="FILE", help="a .ply or .pcd cloud instead of a capture")
    studio.add_argument(
        "--policy", metavar="CHECKPOINT|module:factory", help="default: the bundled policy"
    )
    studio.add_argument(
        "--session", metavar="FILE", help="session file (default DATA_DIR/studio_session.json)"
    )
    studio.add_argument(
        "--device",
        choices=["cpu", "cuda"],
        default="cpu",
        help="where the preview and the rollout run the policy, the field, the robot model and "
        "the sampler",
    )
    studio.set_defaults(run=_studio)

    report = commands.add_parser(
        "report",
        help="render docs/experiments.md (and the README's headline table) from docs/results/",
        formatter_class=HelpFormatter,
    )
    report.add_argument(
        "--results", type=Path, metavar="DIR", help="the results files (default: docs/results/)"
    )
    report.add_argument(
        "--out",
        type=Path,
        metavar="FILE",
        help="write the page here instead (default: docs/experiments.md and the README's table)",
    )
    report.add_argument(
        "--overwrite", action="store_true", help="replace an --out file not made by report"
    )
    report.add_argument(
        "--check",
        action="store_true",
        help="write nothing; exit 1 if the page or the README's table differs from the rendering",
    )
    report.set_defaults(run=_report)

    from studio.commands.wrist_path import add_arguments as add_wrist_path_arguments

    wrist_path = commands.add_parser(
        "wrist-path",
        help="a wrist path from a video of an ArUco marker on the wrist (or --calibrate a camera)",
        description="A wrist path file (the studio's format) from a video of an ArUco marker worn "
        "on the back\nof the wrist, seen by a camera whose intrinsics and pose CAMERA.json gives; "
        "or, with\n--calibrate, a camera's intrinsics from a checkerboard video.",
        formatter_class=HelpFormatter,
    )
    add_wrist_path_arguments(wrist_path)
    wrist_path.set_defaults(run=_wrist_path)

    from studio.eval.arguments import add_arguments, epilog

    evaluate = commands.add_parser(
        "eval",
        help="closed-loop evaluation: the paper's experiments, side by side",
        description="Closed-loop evaluation in PyBullet: an experiment, or a task under chosen\n"
        "conditions; writes results.json, results.md and rates.png to --out.",
        epilog=epilog(),
        formatter_class=HelpFormatter,
    )

    add_arguments(evaluate)
    evaluate.set_defaults(run=_eval)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    args.argv = list(sys.argv[1:] if argv is None else argv)
    if args.data_dir is not None:  # the environment carries it to eval's worker processes too
        os.environ[HOME_ENV] = str(args.data_dir.expanduser().resolve())
    if getattr(args, "repeats", 1) < 1:
        print("omniguide: --repeats must be >= 1", file=sys.stderr)
        return 2
    if getattr(args, "device", "cpu") == "cuda" and not cuda_available():
        print(
            f"omniguide {args.command}: --device cuda: no CUDA device "
            "(torch.cuda.is_available() is False)",
            file=sys.stderr,
        )
        return 2
    try:
        return args.run(args)
    except (FileExistsError, FileNotFoundError, ValueError) as error:
        print(f"omniguide: {error}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
