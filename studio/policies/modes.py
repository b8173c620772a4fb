"""Modes of the base policy: which object an episode goes for and with which grasp face.

A demonstration episode has one mode, (slot, face): the candidate it picks (its index among the
scene's candidates; for the drawer task top 0 / bottom 1) and the grasp face drawn by its style
(the index in studio.expert.YAW_FACES). A mode-conditioned network sees the mode as a one-hot
of SLOTS + FACES values appended to the normalised observation; trained with the mode dropped (all
zeros) in MODE_DROPOUT of the samples, so the zero vector is the unconditioned mixture (what
`BasePolicy.prepare` gives).

Told a mode, such a network commits to it for the whole episode. Unguided, the mode is drawn once
per episode from the demonstrators' own distribution: the object uniformly among the candidates
(the drawer: either), the face uniformly among the four (studio.expert.draw_style). A guided
episode's mode is chosen by the guidance energy of an imagined look-ahead (studio.mode_choice).

A learnt p(mode | observation) head was tried and dropped: trained on every chunk's observation it
was confident where the data is uniform (multi_choice, seed 100: p(slot) = 0.82 / 0.14 / 0.04 at
the start), since each episode's cube positions and start pose identify its mode.
"""

from __future__ import annotations

from itertools import product

import torch
from torch import Tensor

SLOTS = 4  # studio.policies.observation.CANDIDATE_SLOTS; the drawer uses the first two
FACES = 4  # len(studio.expert.YAW_FACES)
MODE_SIZE = SLOTS + FACES
MODE_DROPOUT = 0.2
DRAWER_FACE = 1  # YAW_FACES.index(0): a drawer episode's face label

Mode = tuple[int, int]  # (slot, face index)


def one_hot(modes: Tensor) -> Tensor:
    """(N, 2) integer (slot, face) -> (N, SLOTS + FACES) float; a negative slot gives zeros."""
    out = torch.zeros(modes.shape[0], MODE_SIZE)
    given = modes[:, 0] >= 0
    rows = torch.nonzero(given).flatten()
    out[rows, modes[given, 0]] = 1.0
    out[rows, SLOTS + modes[given, 1]] = 1.0
    return out


def mode_vector(mode: Mode | None, device: torch.device | str = "cpu") -> Tensor:
    """The (1, MODE_SIZE) conditioning of one mode; None gives the unconditioned zeros."""
    if mode is None:
        return torch.zeros(1, MODE_SIZE, device=device)
    return one_hot(torch.tensor([mode])).to(device)


def mode_rows(mode: Mode | None, rows: int) -> Tensor:
    """(rows, 2) copies of `mode` as BasePolicy.condition takes them; None gives slot −1."""
    return torch.tensor([mode if mode is not None else (-1, 0)]).expand(rows, 2)


def task_modes(kind: str, slots: int) -> list[Mode]:
    """Every mode a task has, as the demonstrator draws them: for a pick or reach task each of
    the `slots` candidates with each of the FACES grasp faces; for the drawer task each drawer,
    with the face the demonstrator always uses there (YAW_FACES' 0)."""
    if kind == "drawer":
        return [(s, DRAWER_FACE) for s in range(min(slots, 2))]
    return list(product(range(slots), range(FACES)))
