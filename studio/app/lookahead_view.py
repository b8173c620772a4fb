"""The Look-ahead view, as pure functions: what a look-ahead imagined and how it scored, to draw.

A mode-conditioned policy's mode is chosen by the mode look-ahead (studio.control.mode_choice): each
mode's policy rolled out in imagination for a few chunks and scored by the re-plan's guidance.
The view shows each mode's imagined future as the grasp frame's path, coloured by that mode's
look-ahead energy (green lowest, red highest: low is good), the mode the planner committed to
highlighted, and the energies listed. The paths are read off the very chunks the chooser scored
(ModeChooser.imagined), so what is drawn is what chose. For an unconditioned policy with the noise
look-ahead on (studio.control.noise_choice) the groups are its initial-noise candidates instead.
Nothing here touches viser (lookahead_panel.py draws it). Units: metres; world frame, z up.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import torch

from energies import Panda
from studio.control.imagination import Imagined
from studio.control.mode_choice import TIE
from studio.policies.modes import FRONT, Mode

Colour = tuple[int, int, int]
LOW_COLOUR: Colour = (40, 200, 90)  # the lowest look-ahead energy
HIGH_COLOUR: Colour = (230, 50, 40)  # the highest
UNSCORED_COLOUR: Colour = (140, 140, 140)  # an infinite (NaN) energy
NOTHING = (
    "Nothing to look ahead: the policy takes no mode, and the noise look-ahead is off "
    "(sampler: init_selection and init_lookahead)."
)


@dataclass(frozen=True)
class LookaheadView:
    """One look-ahead's candidates: G groups (modes or noises) of S imagined rollouts each."""

    kind: Literal["mode", "noise"]
    labels: tuple[str, ...]  # (G,) "slot 0, face 1", or "noise 3"
    paths: np.ndarray  # (G, S, P, 3) the grasp frame along each imagined rollout
    energies: np.ndarray  # (G,) each group's look-ahead energy (its rollouts' mean)
    chosen: int  # the group the planner committed to
    chunks: int  # imagined chunks per rollout

    @property
    def lowest(self) -> int:
        return int(np.argmin(np.nan_to_num(self.energies, nan=np.inf)))


def mode_label(mode: Mode) -> str:
    """A mode as the page names it: "slot 0, face 2", or "slot 1, front"."""
    slot, face = mode
    return f"slot {slot}, {'front' if face == FRONT else f'face {face}'}"


def imagined_paths(imagined: Imagined, robot: Panda) -> np.ndarray:
    """(G, S, P, 3) the grasp frame along each imagined rollout: each chunk's executed actions
    (where the next chunk starts from) and the last chunk whole, P = (chunks − 1)·execute + H.
    The look-ahead scores every waypoint of every chunk; an earlier chunk's unexecuted tail is
    left out of the path because the imagined arm never goes there."""
    count, rows, horizon, dim = imagined.chunks.shape
    q = imagined.chunks.reshape(-1, dim)[:, :7].to(robot.dtype)
    with torch.no_grad():
        ee = robot.forward(q).ee_pos.reshape(count, rows, horizon, 3).cpu().numpy()
    parts = [ee[k, :, : imagined.execute] for k in range(count - 1)] + [ee[-1]]
    path = np.concatenate(parts, axis=1)  # (G·S, P, 3)
    return path.reshape(rows // imagined.samples, imagined.samples, -1, 3)


def mode_view(modes: list[Mode], imagined: Imagined, chosen: Mode, robot: Panda) -> LookaheadView:
    """The mode look-ahead of `modes` (ModeChooser.imagined) that committed to `chosen`."""
    return LookaheadView(
        kind="mode",
        labels=tuple(mode_label(m) for m in modes),
        paths=imagined_paths(imagined, robot),
        energies=imagined.energies.detach().cpu().double().numpy(),
        chosen=modes.index(chosen),
        chunks=int(imagined.chunks.shape[0]),
    )


def noise_view(imagined: Imagined, sample: int, candidates: int, robot: Panda) -> LookaheadView:
    """The noise look-ahead's `candidates` noises of guided sample `sample` (groups come sample by
    sample, as the sampler flattens (B, N)); the lowest energy is the noise the sampler kept."""
    mine = slice(sample * candidates, (sample + 1) * candidates)
    energies = imagined.energies.detach().cpu().double().numpy()[mine]
    return LookaheadView(
        kind="noise",
        labels=tuple(f"noise {k + 1}" for k in range(candidates)),
        paths=imagined_paths(imagined, robot)[mine],
        energies=energies,
        chosen=int(np.argmin(np.nan_to_num(energies, nan=np.inf))),
        chunks=int(imagined.chunks.shape[0]),
    )


def energy_colours(energies: np.ndarray) -> np.ndarray:
    """(G,) energies -> (G, 3) uint8 colours: LOW_COLOUR at the lowest finite energy, HIGH_COLOUR
    at the highest, linear between; UNSCORED_COLOUR for an infinite or NaN one."""
    finite = np.isfinite(energies)
    out = np.tile(np.array(UNSCORED_COLOUR, np.float64), (len(energies), 1))
    if finite.any():
        low, high = energies[finite].min(), energies[finite].max()
        t = (energies[finite] - low) / (high - low) if high > low else np.zeros(finite.sum())
        out[finite] = (1 - t)[:, None] * LOW_COLOUR + t[:, None] * HIGH_COLOUR
    return np.round(out).astype(np.uint8)


def lookahead_text(view: LookaheadView | None) -> str:
    """The Look-ahead folder's list: each candidate's energy, the chosen one marked."""
    if view is None:
        return NOTHING
    what = "mode" if view.kind == "mode" else "initial noise"
    lines = [
        f"Each {what}'s energy over {view.chunks} imagined chunks (low is good; "
        "green lowest, red highest):",
        "",
    ]
    for k, (label, energy) in enumerate(zip(view.labels, view.energies, strict=True)):
        line = f"- {label}: {energy:.2f}"
        if k == view.chosen:
            line = f"- **{label}: {energy:.2f} (chosen)**"
        lines.append(line)
    if view.energies[view.chosen] > view.energies[view.lowest] + TIE:
        lines += ["", "The chosen mode is kept: no other scored low enough to switch to."]
    return "\n".join(lines)
