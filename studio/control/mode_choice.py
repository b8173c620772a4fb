"""Which mode a mode-conditioned base policy commits to in an episode (studio.policies.modes).

Unguided, the mode is drawn once, at the first re-plan, from the demonstrators' distribution
(studio.policies.modes.task_modes, weighted by mode_weights) and kept: the prior's own
hierarchical sample. Guided, every re-plan scores all the task's modes by the guidance energy of
a look-ahead: each mode's policy is rolled out in imagination for a few chunks (executing
`execute` actions of each, as eval does, the next observation read off the chunk: joints, finger,
grasp frame by forward kinematics, objects where they are; studio.control.imagination, shared with
studio.control.noise_choice), the same noise for every mode, and each imagined chunk is scored by
the re-plan's guidance. A mode is kept until another one's look-ahead energy falls below
`switch_ratio` of its own, so an episode does not flip between near-equal modes; ties (say,
every energy 0 before any obstacle is near) go to a uniform draw among the tied modes. A task
whose instruction leaves one mode (the drawer it names, `modes_of`) imagines nothing.

A mode whose own look-ahead energy is at most `keep_below` is kept whatever the others score. A
change of face mid-episode costs the hand a turn that no demonstration makes so late, and most
changes were made away from modes that only brushed a barrier. 30 is one collision sphere
touching an obstacle at one imagined waypoint under collision_narrow.json's weight
(10 × -log 0.05, energies.terms.collision); a smaller energy is an intrusion into the barrier,
which the guidance of the sampled chunk pushes back. Never changing at all (keep_below = inf)
costs a scene whose obstacle comes after the first choice. The evidence: docs/calibration.md.
A checkpoint calibrated so (`keeps_first_mode`, `committed`) keeps its choice for the obstacles
it was made among: later re-plans imagine nothing, since no imagined rollout could change it,
until an obstacle turns up where none was seen (`NewObstacles`: an occupied voxel more than
`NEW_OBSTACLE_REACH` voxels from every voxel seen since the choice; an obstacle that appears or
moves after the first re-plan). That re-plan imagines every mode again but the current one's
half-turn twin (`half_turn`: the symmetric hand puts its fingers where the current face does, so
the new obstacle is in its way too; its imagined hand scores low only by holding back while the
wrist turns), switches by the switching rule (`reopened_keep_below`), and the choice holds again
for what it has now seen. The reach is for the arm's own moves, which hide and show parts of a
static obstacle next to parts already seen: those do not re-open the choice.

The look-ahead leaves the support term unscored (`unscored`). Imagined chunks are the policy's
commanded joint targets fed back as observations: at the grasp the policy commands the fingers
below the surface the real arm rests on, and the error compounds over six chunks, so imagined
hands sink under the table. Scored, that artefact outweighs the obstacles and flips the face from
re-plan to re-plan (docs/calibration.md). The support term still guides every sampled chunk.

The last look-ahead's imagined chunks are kept (`imagined_again`) with everything they were
computed from: a look-ahead from the same policy, robot, observation, modes, settings and
generator state (the studio's preview after a slider moved a weight: the guidance scores them,
it does not make them) takes them instead of imagining again, and leaves the generator where
imagining left it, so the choice and all that follows are the same bits. An episode's re-plans
never repeat an observation; `forget_imagined` empties it for a benchmark that times the same
re-plan over and over.

This is initial-noise selection one level up: the paper's best-of-N picks a noise sample by its
energy, this picks the behaviour the noise is decoded into, by the energy of where it leads.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
import torch
from scipy import ndimage
from torch import Tensor

from energies import Panda
from energies.config import TermConfig, term_kinds
from energies.guidance import Guidance
from studio.control.imagination import Imagined, imagined_rollout, rollout_energies
from studio.policies.modes import FACES, Mode, mode_weights, task_modes
from studio.policies.network import BasePolicy
from studio.policies.observation import CANDIDATE_SLOTS
from studio.sim.scene import DRAWERS
from studio.sim.world import World

TIE = 1e-6  # look-ahead energies this close count as equal
# An occupied voxel farther than this (Chebyshev, in voxels) from every one seen is a new obstacle.
NEW_OBSTACLE_REACH = 2


@dataclass(frozen=True)
class LookaheadSettings:
    chunks: int = 6  # imagined chunks per mode
    samples: int = 4  # imagined rollouts per mode, their energies averaged
    execute: int = 8  # of each imagined chunk, as eval executes (studio.control.rollout.EXECUTE)
    switch_ratio: float = 0.5  # another mode must score below this fraction of the current one
    keep_below: float = 30.0  # a mode scoring at most this is kept whatever the others score
    unscored: tuple[str, ...] = ("support",)  # term kinds the look-ahead leaves out (see above)
    # keep_below for the re-plan where a new obstacle re-opens a committed choice
    reopened_keep_below: float = 30.0

    def __post_init__(self) -> None:
        if self.chunks < 1 or self.samples < 1 or not 2 <= self.execute <= 16:
            raise ValueError("LookaheadSettings: chunks ≥ 1, samples ≥ 1 and 2 ≤ execute ≤ 16")
        if not 0.0 < self.switch_ratio <= 1.0:
            raise ValueError("LookaheadSettings.switch_ratio must be in (0, 1]")
        if not (self.keep_below >= 0.0 and self.reopened_keep_below >= 0.0):
            raise ValueError("LookaheadSettings.keep_below and reopened_keep_below must be >= 0")
        unknown = set(self.unscored) - set(term_kinds())
        if unknown:
            raise ValueError(
                f"LookaheadSettings.unscored: unknown term kinds {sorted(unknown)}; "
                f"kinds are {term_kinds()}"
            )

    def scored(self, terms: tuple[TermConfig, ...]) -> tuple[TermConfig, ...]:
        """The re-plan's guidance terms that score the look-ahead."""
        return tuple(t for t in terms if t.kind not in self.unscored)


LOOKAHEAD = LookaheadSettings()


def slot_count(world: World) -> int:
    """How many slots hold something to choose: the two drawers, or the scene's candidates."""
    if world.scene.task.kind == "drawer":
        return 2
    return min(len(world.scene.candidates()), CANDIDATE_SLOTS)


def modes_of(world: World, front: bool = False) -> list[Mode]:
    """The task's modes; a reach's front ones with `front` (a policy that knows them). For the
    drawer task only the drawer the instruction names: its word is the mode's slot (top 0,
    bottom 1, as the demonstrations are labelled), so the policy is told it as one that reads
    the instruction is. A pick's named colour is not a slot: which candidate it names is left to
    the look-ahead and the guidance."""
    task = world.scene.task
    modes = task_modes(task.kind, slot_count(world), front)
    if task.kind == "drawer":
        return [m for m in modes if m[0] == DRAWERS.index(task.drawer)]
    return modes


def draw_mode(modes: list[Mode], generator: torch.Generator) -> Mode:
    """One of `modes` with the demonstrators' probabilities (mode_weights: uniform over objects
    and faces; a reach from the front in half the draws)."""
    weights = mode_weights(modes)
    if len(set(weights)) == 1:  # uniform: one randint, the draw the shipped figures were made by
        return modes[int(torch.randint(len(modes), (1,), generator=generator))]
    chosen = torch.multinomial(torch.tensor(weights), 1, generator=generator)
    return modes[int(chosen)]


def imagine(
    policy: BasePolicy,
    robot: Panda,
    context: Tensor,
    modes: list[Mode],
    generator: torch.Generator,
    settings: LookaheadSettings = LOOKAHEAD,
) -> Tensor:
    """Imagined chunks (chunks, M·S, H, 8) in robot units from `context`: S = settings.samples
    rollouts of each of the M modes, row m·S + k the k-th of mode m; the k-th rollouts of all
    modes share their noise (common random numbers, so modes differ by the mode, not the draw)."""
    count = settings.samples
    raw = policy.raw_observation(context).expand(len(modes) * count, -1)
    told = torch.tensor(modes).repeat_interleave(count, 0)
    return imagined_rollout(
        policy,
        robot,
        raw,
        lambda seen: policy.condition(seen, told),
        generator,
        count,
        settings.chunks,
        settings.execute,
    )


# (policy, key, chunks, the generator's state after imagining them): the last look-ahead's; the
# policy held, so no other one can take its place (and its id) while it is kept
_LAST_IMAGINED: tuple[BasePolicy, tuple, Tensor, Tensor] | None = None


def _imagined_key(
    robot: Panda,
    context: Tensor,
    modes: list[Mode],
    generator: torch.Generator,
    settings: LookaheadSettings,
) -> tuple:
    base = robot.T_world_base.detach().cpu().numpy().tobytes()
    seen = context.detach().cpu().numpy().tobytes()
    return (base, str(robot.device), robot.dtype, seen, tuple(modes), settings,
            generator.get_state().numpy().tobytes())  # fmt: skip


def imagined_again(
    policy: BasePolicy,
    robot: Panda,
    context: Tensor,
    modes: list[Mode],
    generator: torch.Generator,
    settings: LookaheadSettings = LOOKAHEAD,
) -> Tensor:
    """`imagine`, or the last look-ahead's chunks where it was computed from the same inputs
    (the generator then set to where imagining them left it)."""
    global _LAST_IMAGINED
    key = _imagined_key(robot, context, modes, generator, settings)
    if _LAST_IMAGINED is not None and _LAST_IMAGINED[0] is policy and _LAST_IMAGINED[1] == key:
        generator.set_state(_LAST_IMAGINED[3])
        return _LAST_IMAGINED[2].clone()
    chunks = imagine(policy, robot, context, modes, generator, settings)
    _LAST_IMAGINED = (policy, key, chunks.clone(), generator.get_state())
    return chunks


def forget_imagined() -> None:
    """Empties the kept look-ahead, so the next one imagines (a benchmark's repeat)."""
    global _LAST_IMAGINED
    _LAST_IMAGINED = None


def lookahead_energies(
    chunks: Tensor, robot: Panda, guidance: Guidance, samples: int = 1
) -> Tensor:
    """(chunks, M·S, H, 8) robot-unit chunks -> (M,) each mode's guidance energy summed over
    the chunks and averaged over its S = `samples` rollouts (NaN counts as +inf)."""
    return rollout_energies(chunks, robot, guidance, samples)


def committed(settings: LookaheadSettings, policy: BasePolicy) -> LookaheadSettings:
    """`settings` for `policy`: keep_below = inf (the first choice holds) for a checkpoint that
    keeps its first mode, else as they are."""
    return replace(settings, keep_below=math.inf) if policy.keeps_first_mode else settings


def switch_to(
    current: Mode | None, scores: dict[Mode, float], ratio: float, keep_below: float = 0.0
) -> list[Mode] | None:
    """The modes to draw the next one from (those tied for the lowest look-ahead energy), or None
    to keep `current`: kept while its energy is at most `keep_below`, else unless the lowest
    energy is below `ratio` of the current mode's."""
    best = min(scores.values())
    tied = [m for m, e in scores.items() if e <= best + TIE]
    if current is None:
        return tied
    own = scores.get(current, float("inf"))
    if current in tied or own <= keep_below or not best < ratio * own:
        return None
    return tied


def half_turn(mode: Mode) -> Mode | None:
    """The top-down face a half turn from `mode`'s, on the same object (None for a reach from
    the front): the Panda hand is symmetric under that turn, so it puts the fingers and the hand
    where `mode` puts them and differs only by the wrist's angle."""
    slot, face = mode
    return None if face >= FACES else (slot, (face + 2) % FACES)


class NewObstacles:
    """The obstacle voxels seen since a choice, grown by NEW_OBSTACLE_REACH; tells whether a
    re-plan's occupancy (a bool voxel grid, None: no obstacle seen) holds a new obstacle."""

    def __init__(self) -> None:
        self.near: np.ndarray | None = None  # every voxel within reach of one seen

    def start(self, occupied: np.ndarray | None) -> None:
        """Forget what was seen; from now on, `occupied` is what was seen."""
        self.near = None
        self.seen(occupied)

    def seen(self, occupied: np.ndarray | None) -> bool:
        """Whether `occupied` holds a voxel out of reach of all seen so far; it counts as seen."""
        if occupied is None or not occupied.any():
            return False
        if self.near is None or self.near.shape != occupied.shape:
            self.near = np.zeros(occupied.shape, dtype=bool)
        new = occupied & ~self.near
        if not new.any():
            return False
        reach = ndimage.generate_binary_structure(3, 3)  # the 26 neighbours: Chebyshev steps
        self.near |= ndimage.binary_dilation(new, reach, iterations=NEW_OBSTACLE_REACH)
        return True


class ModeChooser:
    """Holds an episode's mode; `drawn` for the unguided policy, `chosen` under guidance."""

    def __init__(self, settings: LookaheadSettings = LOOKAHEAD) -> None:
        self.settings = settings
        self.mode: Mode | None = None
        self.obstacles = NewObstacles()  # what the committed choice was made among
        self.history: list[tuple[Mode, dict[Mode, float]]] = []  # per guided choice
        # the last guided choice's modes and look-ahead, as it chose (the studio draws them)
        self.imagined: tuple[list[Mode], Imagined] | None = None

    def drawn(self, world: World, generator: torch.Generator, front: bool = False) -> Mode:
        """The episode's mode, drawn at the first call (`front`: the policy knows FRONT)."""
        if self.mode is None:
            self.mode = draw_mode(modes_of(world, front), generator)
        return self.mode

    def chosen(
        self,
        policy: BasePolicy,
        world: World,
        context: Tensor,
        robot: Panda,
        guidance: Guidance,
        generator: torch.Generator,
        obstacles: np.ndarray | None = None,
    ) -> Mode:
        """The mode for this re-plan; `obstacles`: its obstacle voxels (a bool grid, the same
        grid at every re-plan; None: none seen), which a committed choice holds for."""
        settings = self.settings
        options = modes_of(world, policy.knows_front)
        if len(options) == 1:  # nothing to choose: no imagined rollout could change it
            self.mode, self.imagined = options[0], None
            self.history.append((self.mode, {}))
            return self.mode
        keep_below = settings.keep_below
        if self.mode in options and keep_below == math.inf:
            if not self.obstacles.seen(obstacles):  # kept whatever they score
                self.history.append((self.mode, {}))
                return self.mode
            keep_below = settings.reopened_keep_below  # a new obstacle: chosen again
            twin = half_turn(self.mode)
            options = [m for m in options if m != twin]
        elif keep_below == math.inf:  # the choice that will hold, and what it is made among
            self.obstacles.start(obstacles)
        chunks = imagined_again(policy, robot, context, options, generator, settings)
        energy = lookahead_energies(chunks, robot, guidance, settings.samples)
        self.imagined = (options, Imagined(chunks, energy, settings.samples, settings.execute))
        scores = {m: float(e) for m, e in zip(options, energy, strict=True)}
        among = switch_to(self.mode, scores, settings.switch_ratio, keep_below)
        mode = self.mode
        if among is not None or mode is None:  # (switch_to never keeps an unset mode)
            mode = draw_mode(among or options, generator)
        self.mode = mode
        self.history.append((mode, scores))
        return mode
