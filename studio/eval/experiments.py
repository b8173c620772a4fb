"""The paper's experiments, each one command: `omniguide eval --experiment NAME`.

Each names its tasks, conditions and guidance config (studio/eval/configs/NAME.json), and the
config it takes for a mode-conditioned policy (studio.policies.modes): the mode checkpoints were
calibrated with narrower barriers, a weaker attractor and the freeze zone in composition, and,
told the drawer the instruction names, the imitation guidance without the initial-noise
selection (docs/calibration.md). The sensitivity sweep runs `denoise` (initial-noise selection
off, as the paper does) with the collision weight set to each value of SENSITIVITY_WEIGHTS. The
collision experiment includes no_harm, where the base policy already succeeds safely next to
obstacles inside the barrier: guidance there must keep success, not trade it for safety, so the
collision experiment (and the sweep and the latency run on its clutter scene) takes the narrow
barriers for every policy: the wide ones of collision.json hold the hand off a target the base
policy reaches safely. The families experiment runs the four scene families
(studio.sim.scene_family), a new layout per seed, with the narrow barriers too, chosen on
calibration seeds of the families; on family_choice, whose instruction names one of several
cubes, the unconditioned policy (which does not read the instruction) takes the attractor as
well (`task_configs`). A mode-conditioned policy takes the attractor in every family: scored
by the barriers alone, its look-ahead and initial-noise selection chose the modes and noises whose
hand held back from the cube, and timed out. The attractor scores those choices and leaves the
denoising to the barriers (families_modes.json, `sampler.score_only`), except on family_choice,
where it steers the hand to the named cube (composition_modes.json). The
reactivity experiment keeps the wide barriers for the unconditioned policy: its single approach
cannot pass the intruder either way, and the wide ones keep it clear.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from studio import paths

# The shipped configs are read through studio.configs; these names stay importable from here.
from studio.configs import CONFIG_DIR as CONFIG_DIR
from studio.configs import default_config as default_config
from studio.configs import default_config_name as default_config_name
from studio.configs import shipped_config

if TYPE_CHECKING:  # energies imports torch: the command line's parser imports this module
    from energies.config import GuidanceConfig


@dataclass(frozen=True)
class Experiment:
    name: str
    number: int
    tasks: tuple[str, ...]
    conditions: tuple[str, ...]
    config: str  # file name in CONFIG_DIR
    modes_config: str  # the same, for a mode-conditioned policy
    sweep: tuple[float, ...] = ()  # collision weights, for the sensitivity sweep
    # (task, config, modes_config) for a task that takes other configs than the experiment's
    task_configs: tuple[tuple[str, str, str], ...] = ()

    def config_name(self, conditioned: bool = False, task: str | None = None) -> str:
        """The config file for `task` (the experiment's own unless `task_configs` names it)."""
        for name, config, modes_config in self.task_configs:
            if name == task:
                return modes_config if conditioned else config
        return self.modes_config if conditioned else self.config


# The family a scene no experiment names is configured as when its instruction names one of
# several cubes (studio.configs.default_config_name).
CHOICE_FAMILY = "family_choice"

# Around the shipped λ_C = 10 (the paper clip: per waypoint, per term, α = 1): 0.1 to 100.
SENSITIVITY_WEIGHTS = tuple(float(w) for w in np.geomspace(0.1, 100.0, 7))

EXPERIMENTS = {
    e.name: e
    for e in (
        Experiment(
            "collision",
            1,
            ("clutter_pick", "shelf_reach", "no_harm"),
            ("base", "init", "denoise", "full", "posthoc"),
            "collision_narrow.json",
            "collision_narrow.json",
        ),
        Experiment(
            "semantic",
            2,
            ("multi_choice",),
            ("base", "full"),
            "semantic.json",
            "semantic_modes.json",
        ),
        Experiment(
            "composition",
            3,
            ("clutter_multi_choice",),
            ("base", "semantic", "collision", "semantic+collision"),
            "composition.json",
            "composition_modes.json",
        ),
        Experiment(
            "sensitivity",
            4,
            ("clutter_pick",),
            ("denoise",),
            "collision_narrow.json",
            "collision_narrow.json",
            SENSITIVITY_WEIGHTS,
        ),
        Experiment(
            "imitation",
            5,
            ("drawer",),
            ("base", "demodiffusion", "full"),
            "imitation.json",
            # told its drawer, a mode policy loses episodes to the demo energy's noise selection
            "imitation_modes.json",
        ),
        Experiment(
            "reactivity",
            6,
            ("dynamic",),
            ("base", "full"),
            "collision.json",
            "collision_narrow.json",
        ),
        Experiment(
            "latency",
            7,
            ("clutter_pick",),
            ("base", "full"),
            "collision_narrow.json",
            "collision_narrow.json",
        ),
        Experiment(
            "families",
            8,
            ("family_clutter", "family_barrier", "family_support", "family_choice"),
            ("base", "full"),
            "collision_narrow.json",  # calibrated on the families
            # a mode policy's look-ahead and noise selection, scored by the barriers alone,
            # prefer a hand that stays back from the cube: the attractor scores the approach,
            # and only the barriers steer
            "families_modes.json",
            # The instruction names one of several cubes: a policy needs the attractor to steer
            # it to the one named (the unconditioned one does not read the instruction), the
            # barriers narrow as in the rest of the families.
            task_configs=((CHOICE_FAMILY, "composition_narrow.json", "composition_modes.json"),),
        ),
    )
}


def experiment_config(
    experiment: Experiment, conditioned: bool = False, task: str | None = None
) -> GuidanceConfig:
    """The experiment's config for `task` (its own where the experiment names one);
    `conditioned`: the one for a mode-conditioned policy."""
    return shipped_config(experiment.config_name(conditioned, task))


def recording_path(task: str, instruction_drawer: str | None) -> Path | None:
    """The wrist path a task imitates: drawer_{top,bottom}.json for the drawer, from the user's
    recordings folder if it is there, else the shipped recordings/."""
    if task != "drawer" or instruction_drawer is None:
        return None
    name = f"drawer_{instruction_drawer}.json"
    return paths.find("recordings", name) or paths.recordings_dir() / name
