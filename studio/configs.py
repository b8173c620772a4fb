"""The shipped guidance configs: where they are, one by name, and the one a task takes.

They live in studio/eval/configs/ beside the experiments that calibrated them; eval, the studio
and the benchmarks read them through this module, so none reaches into another's folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # energies imports torch: the command line's parser imports this module
    from energies.config import GuidanceConfig
    from studio.sim.scene import Scene

CONFIG_DIR = Path(__file__).resolve().parent / "eval" / "configs"


def shipped_config(name: str) -> GuidanceConfig:
    """The shipped config file `name` (e.g. "collision.json"), validated."""
    from energies.config import load

    return load(CONFIG_DIR / name)


def default_config_name(task: str, conditioned: bool = False) -> str:
    """The config file of the first experiment that runs `task` (for a single --task run); a
    task no experiment names (single_pick, a scene of the user's) takes the families' config,
    the one calibrated on layouts nobody placed by hand, for the family of its kind: a scene
    whose instruction names one of several cubes takes family_choice's, so a policy that does
    not read the instruction is told which cube by the attractor. `conditioned`: the config
    for a mode-conditioned policy."""
    # The experiments' table says which config each was calibrated with; it is plain data.
    from studio.eval.experiments import CHOICE_FAMILY, EXPERIMENTS

    for e in EXPERIMENTS.values():
        if task in e.tasks:
            return e.config_name(conditioned, task)
    like = CHOICE_FAMILY if names_one_of_several(task) else None
    return EXPERIMENTS["families"].config_name(conditioned, like)


def names_one_of_several(task: str) -> bool:
    """Whether scene `task`'s pick instruction names one of several objects it could pick: the
    file's candidates, or a family's drawn distractor cubes."""
    from studio.sim.scene import load_named

    scene = load_named(task)
    family = scene.generator
    drawn = family is not None and any(family.most_cubes(v) for v in range(len(family.variants)))
    return scene.task.kind == "pick" and (len(scene.candidates()) > 1 or drawn)


def default_config(task: str, conditioned: bool = False) -> GuidanceConfig:
    return shipped_config(default_config_name(task, conditioned))


def placed_config(config: GuidanceConfig, scene: Scene) -> GuidanceConfig:
    """`config` with what eval fills in at run time put in place for `scene` at its start, for
    a session that edits fixed positions (the studio): a term that reads the perceived target
    (the attractor, the orientation) is placed on the task's target, and one that reads the
    task's wrist path gets the task's recording, moved with its anchor (eval's `placed`), or is
    left out when the task has none. The studio's rollout then runs what eval runs."""
    from dataclasses import replace

    import numpy as np

    from energies.terms import registry
    from studio.eval.experiments import recording_path
    from studio.wrist.path import load as load_wrist_path

    drawer = scene.task.drawer if scene.task.kind == "drawer" else None
    recording = recording_path(scene.name, drawer)
    target = tuple(float(v) for v in scene.target.position)
    terms = []
    for term in config.terms:
        reads = registry.kind_of(term).reads
        if "target" in reads:
            term = replace(term, target=target)
        if "wrist_path" in reads:
            if recording is None:
                continue
            path = load_wrist_path(recording)
            anchor = None if path.anchor is None else scene.object(path.anchor).position
            positions = path.placed(None if anchor is None else np.asarray(anchor))
            timestamps = None if path.timestamps is None else tuple(path.timestamps.tolist())
            term = replace(
                term,
                name=f"demo:{recording.stem}",
                path=tuple(map(tuple, positions.tolist())),
                timestamps=timestamps,
            )
        terms.append(term)
    return replace(config, terms=tuple(terms))
