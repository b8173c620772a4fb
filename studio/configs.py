"""The shipped guidance configs: where they are, one by name, and the one a task takes.

They live in studio/eval/configs/ beside the experiments that calibrated them; eval, the studio
and the benchmarks read them through this module, so none reaches into another's folder.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # energies imports torch: the command line's parser imports this module
    from energies.config import GuidanceConfig

CONFIG_DIR = Path(__file__).resolve().parent / "eval" / "configs"


def shipped_config(name: str) -> GuidanceConfig:
    """The shipped config file `name` (e.g. "collision.json"), validated."""
    from energies.config import load

    return load(CONFIG_DIR / name)


def default_config_name(task: str, conditioned: bool = False) -> str:
    """The config file of the first experiment that runs `task` (for a single --task run); a
    task no experiment names (single_pick, a scene of the user's) takes the families' config,
    the one calibrated on layouts nobody placed by hand. `conditioned`: the config for a
    mode-conditioned policy."""
    # The experiments' table says which config each was calibrated with; it is plain data.
    from studio.eval.experiments import EXPERIMENTS

    for e in EXPERIMENTS.values():
        if task in e.tasks:
            return e.config_name(conditioned)
    return EXPERIMENTS["families"].config_name(conditioned)


def default_config(task: str, conditioned: bool = False) -> GuidanceConfig:
    return shipped_config(default_config_name(task, conditioned))
