"""Modes of the base policy: which object an episode goes for and with which grasp face.

A demonstration episode has one mode, (slot, face): the candidate it picks (its index among the
scene's candidates; for the drawer task top 0 / bottom 1) and the grasp face drawn by its style
(the index in studio.sim.expert.YAW_FACES), or FRONT for a reach from the front (the approach a
target under a board needs; reach tasks only). A mode-conditioned network sees the mode as a
one-hot of SLOTS + FACES + 1 values appended to the normalised observation (checkpoints made
before FRONT have SLOTS + FACES); trained with the mode dropped (all
zeros) in MODE_DROPOUT of the samples, so the zero vector is the unconditioned mixture (what
`BasePolicy.prepare` gives).

Told a mode, such a network commits to it for the whole episode. Unguided, the mode is drawn once
per episode from the demonstrators' own distribution: the object uniformly among the candidates
(the drawer: either), the face uniformly among the four (studio.sim.expert.draw_style); a reach
comes from the front in half the episodes and top-down, as a pick approaches, in the other half
(mode_weights; the reach demonstrations all come from the front, studio.policies.demos). A guided
episode's mode is chosen by the guidance energy of an imagined look-ahead
(studio.control.mode_choice).

A learnt p(mode | observation) head was tried and dropped: trained on every chunk's observation it
was confident where the data is uniform (multi_choice, seed 100: p(slot) = 0.82 / 0.14 / 0.04 at
the start), since each episode's cube positions and start pose identify its mode.
"""

from __future__ import annotations

from itertools import product

import torch
from torch import Tensor

SLOTS = 4  # studio.policies.observation.CANDIDATE_SLOTS; the drawer uses the first two
FACES = 4  # len(studio.sim.expert.YAW_FACES)
FRONT = FACES  # the face index of a reach from the front (studio.sim.expert's "front" approach)
MODE_SIZE = SLOTS + FACES + 1  # slot one-hot, face one-hot, front
MODE_SIZES = (SLOTS + FACES, MODE_SIZE)  # a network's one-hot: made before FRONT, or now
MODE_DROPOUT = 0.2
DRAWER_FACE = 1  # YAW_FACES.index(0): a drawer episode's face label

Mode = tuple[int, int]  # (slot, face index)


def one_hot(modes: Tensor, size: int = MODE_SIZE) -> Tensor:
    """(N, 2) integer (slot, face) -> (N, size) float; a negative slot gives zeros. `size` is the
    network's (SLOTS + FACES for checkpoints made before FRONT, which cannot be told FRONT)."""
    if size not in MODE_SIZES:
        raise ValueError(f"a mode one-hot has {SLOTS + FACES} or {MODE_SIZE} values, not {size}")
    if bool((modes[:, 1] >= size - SLOTS).any()):
        raise ValueError(
            f"a face index must be below {size - SLOTS} in a one-hot of {size} values "
            f"(FRONT, {FRONT}, needs {MODE_SIZE})"
        )
    out = torch.zeros(modes.shape[0], size)
    given = modes[:, 0] >= 0
    rows = torch.nonzero(given).flatten()
    out[rows, modes[given, 0]] = 1.0
    out[rows, SLOTS + modes[given, 1]] = 1.0
    return out


def mode_vector(
    mode: Mode | None, device: torch.device | str = "cpu", size: int = MODE_SIZE
) -> Tensor:
    """The (1, size) conditioning of one mode; None gives the unconditioned zeros."""
    if mode is None:
        return torch.zeros(1, size, device=device)
    return one_hot(torch.tensor([mode]), size).to(device)


def mode_rows(mode: Mode | None, rows: int) -> Tensor:
    """(rows, 2) copies of `mode` as BasePolicy.condition takes them; None gives slot −1."""
    return torch.tensor([mode if mode is not None else (-1, 0)]).expand(rows, 2)


def task_modes(kind: str, slots: int, front: bool = False) -> list[Mode]:
    """Every mode a task has, as the demonstrator draws them: for a pick or reach task each of
    the `slots` candidates with each of the FACES grasp faces, and for a reach with a policy
    that knows it (`front`) each candidate from the front as well; for the drawer task each
    drawer, with the face the demonstrator always uses there (YAW_FACES' 0)."""
    if kind == "drawer":
        return [(s, DRAWER_FACE) for s in range(min(slots, 2))]
    faces = [*range(FACES), FRONT] if front and kind == "reach" else range(FACES)
    return list(product(range(slots), faces))


def mode_weights(modes: list[Mode]) -> list[float]:
    """The unguided draw's probabilities of `modes` (from task_modes): uniform, except that a
    reach comes from the front in half the episodes (as studio.sim.expert.draw_style draws a reach's
    approach), so a front mode weighs as much as the FACES top-down ones of its slot together."""
    raw = [float(FACES) if face == FRONT else 1.0 for _, face in modes]
    return [w / sum(raw) for w in raw]
