"""`omniguide train`: generate the scripted demonstrations, train the base policy, save it.

Two recipes: the default makes the bundled checkpoint (base_policy.pt: the mode-conditioned
prior for every task, whose look-ahead keeps its first guided choice), "unconditioned" the plain
flow-matching MLP kept as unconditioned.pt for the ablation. A flag given on its own replaces
that one setting of the recipe.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from tqdm import tqdm

from studio import paths
from studio.policies.checkpoint import BUNDLED, save_policy
from studio.policies.demos import DEFAULT_MIX, REACH_MIX, SUPPORT_MIX, generate
from studio.policies.network import Architecture
from studio.policies.train import TrainSettings, summary, train

# Each recipe's settings; a flag the command line leaves out (None) takes its recipe's value.
RECIPES: dict[str, dict[str, Any]] = {
    "default": {
        "iterations": 30_000,
        "styles": True,
        "modes": True,
        "target_first": True,
        "yaw_target": True,
        "reach": 400,
        "support": 200,
        "keep_first_mode": True,
    },
    "unconditioned": {
        "iterations": 160_000,
        "styles": False,
        "modes": False,
        "target_first": False,
        "yaw_target": False,
        "reach": 0,
        "support": 0,
        "keep_first_mode": False,
    },
}


def recipe_settings(recipe: str, **given: Any) -> dict[str, Any]:
    """`recipe`'s settings with each `given` one that is not None in its place."""
    if recipe not in RECIPES:
        raise ValueError(f"--recipe must be one of {', '.join(RECIPES)}, got {recipe!r}")
    return {**RECIPES[recipe], **{k: v for k, v in given.items() if v is not None}}


def demonstration_mix(reach: int, support: int, scale: float = 1.0) -> dict[str, int]:
    """Demonstrations per scene (as `generate` takes them): the three tasks', then the front
    reaches and the support picks where asked, each count scaled and at least one."""
    counts = {
        **DEFAULT_MIX,
        **({REACH_MIX: reach} if reach else {}),
        **({SUPPORT_MIX: support} if support else {}),
    }
    return {name: max(1, round(count * scale)) for name, count in counts.items()}


def main(
    out: str | None,
    seed: int,
    iterations: int,
    scale: float,
    workers: int,
    overwrite: bool,
    architecture: Architecture = "mlp",
    styles: bool = False,
    grasp_faces: str = "all",
    modes: bool = False,
    target_first: bool = False,
    reach: int = 0,
    yaw_target: bool = False,
    support: int = 0,
    keep_first_mode: bool = False,
) -> int:
    """Train one checkpoint with these settings (`recipe_settings` gives a recipe's)."""
    # A checkout's bundled checkpoint is the source; an install never writes into its package.
    default = BUNDLED if paths.checkout_root() else paths.user_dir() / "checkpoints" / BUNDLED.name
    target = Path(out) if out else default
    if modes and not styles:
        raise ValueError("--modes needs --styles (the unstyled demonstrations have one mode each)")
    if target_first and not modes:
        raise ValueError("--target-first needs --modes (it moves the mode's object first)")
    if yaw_target and not modes:
        raise ValueError("--yaw-target needs --modes (it reads the mode's grasp face)")
    if reach < 0 or (reach and not styles):
        raise ValueError("--reach takes a count ≥ 0, and needs --styles (the front approach)")
    if keep_first_mode and not modes:
        raise ValueError("--keep-first-mode needs --modes (it is the look-ahead's mode rule)")
    if support < 0:
        raise ValueError(f"--support takes a count ≥ 0, got {support}")
    settings = TrainSettings(
        iterations=iterations,
        seed=seed,
        architecture=architecture,
        modes=modes,
        target_first=target_first,
        yaw_target=yaw_target,
    )
    if target.exists() and not overwrite:
        raise FileExistsError(f"{target}: exists; pass --overwrite to replace it")
    mix = demonstration_mix(reach, support, scale)
    start = time.perf_counter()
    with tqdm(total=sum(mix.values()), desc="demonstrations", unit="episode") as bar:
        data = generate(
            mix,
            seed=seed,
            workers=workers,
            styles=styles,
            grasp_faces=grasp_faces,
            progress=lambda *_: bar.update(1),
        )
    demo_seconds = time.perf_counter() - start
    print(
        f"{data.episodes} successful demonstrations ({data.failed} failed), "
        f"{len(data.observations)} chunks, in {demo_seconds:.0f} s"
    )
    start = time.perf_counter()
    with tqdm(total=iterations, desc=f"training ({architecture})", unit="it") as bar:

        def progress(done: int, loss: float) -> None:
            bar.update(100)
            bar.set_postfix(loss=f"{loss:.4f}")

        policy, losses = train(data, settings, progress=progress)
    policy.keeps_first_mode = keep_first_mode  # read at test time, not in training
    train_seconds = time.perf_counter() - start
    meta = {
        "architecture": architecture,
        "styles": styles,
        "grasp_faces": grasp_faces if styles else None,
        "modes": modes,
        "target_first": target_first,
        "yaw_target": yaw_target,
        "keep_first_mode": keep_first_mode,
        "seed": seed,
        "mix": mix,
        "episodes": data.episodes,
        "failed_demonstrations": data.failed,
        "chunks": len(data.observations),
        "iterations": iterations,
        "demonstration_seconds": round(demo_seconds, 1),
        "training_seconds": round(train_seconds, 1),
        **summary(losses),
    }
    save_policy(policy, target, meta, overwrite=overwrite)
    print(
        f"trained in {train_seconds:.0f} s (loss {meta.get('first_loss', 0):.3f} -> "
        f"{meta.get('final_loss', 0):.3f}); wrote {target} "
        f"({target.stat().st_size / 1e6:.1f} MB); total {demo_seconds + train_seconds:.0f} s"
    )
    return 0
