"""Drawing a preview, as pure functions: a preview and the view's options in, what to draw out.

What one preview shows at the options' step and sample:
- per denoising step: the guided paths (a colour per sample), the unguided ones, each term's
  descent arrows, the total gradient's, and the energy plot with its step marker;
- for the picked sample: its clean path, the ghost arm's joints at one waypoint, the collision
  spheres (at that waypoint or on the arm as it stands) and the best-of-N candidates;
- the energy line (L unweighted, with λ·L) of the chosen sample's last step.

The session's wrist paths are drawn from the session alone (path_lines). Nothing here touches
viser: the painter (painter.py) pushes these values to the scene and the panels' handles.
Units: metres; world frame, z up.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from studio.app.preview import Preview
from studio.app.state import Session
from studio.app.views import (
    SPHERES_AT,
    EnergyPlot,
    SphereView,
    arrow_points,
    candidate_segments,
    energy_plot,
    ghost_sphere_view,
    term_colour,
    total_gradient,
)

Colour = tuple[int, int, int]
# one colour per guided sample, in turn
SAMPLE_COLOURS = np.array([[40, 170, 255], [160, 90, 255], [40, 220, 170], [255, 140, 60]])
UNGUIDED_COLOUR: Colour = (150, 150, 150)
CHOSEN_COLOUR: Colour = (255, 220, 0)  # the picked sample's clean path
ACTIVE_PATH_COLOUR: Colour = (70, 120, 240)
PATH_COLOUR: Colour = (150, 160, 190)
LOWEST = "lowest energy"  # the sample choice that leaves the pick to the energies


def segments(paths: np.ndarray) -> np.ndarray:
    """(B, H, 3) polylines -> (B·(H−1), 2, 3) segments."""
    return np.stack([paths[:, :-1], paths[:, 1:]], axis=2).reshape(-1, 2, 3)


@dataclass(frozen=True)
class ViewOptions:
    """What the Watch, Views and Execute folders say about how to show a preview."""

    step: int = 0  # the denoising step shown (clamped to the preview's steps)
    sample: str = LOWEST  # "lowest energy", or a sample's number from 1
    waypoint: int = 16  # the ghost's waypoint, from 1 (clamped to the horizon)
    weighted: bool = False  # the energy plot shows λ·L and their sum, else L
    spheres_at: str = SPHERES_AT[0]  # the ghost's waypoint, or the current arm


@dataclass(frozen=True)
class StepDrawing:
    step: int  # the step drawn
    guided: np.ndarray  # (M, 2, 3) segments of every guided sample's Tweedie path
    guided_colours: np.ndarray  # (M, 2, 3) uint8, per segment end: the sample's colour
    unguided: np.ndarray  # (M, 2, 3) the same noise, no guidance
    arrows: dict[str, tuple[np.ndarray, Colour]]  # term -> ((N, 2, 3) descent arrows, colour)
    total: np.ndarray  # (N, 2, 3) the total gradient's descent arrows, at the same waypoints
    plot: EnergyPlot  # the chosen sample's energies with a marker at the step


@dataclass(frozen=True)
class SampleDrawing:
    picked: int  # the sample shown and executed (0-based)
    chosen: np.ndarray  # (H − 1, 2, 3) its clean path
    ghost: np.ndarray  # (8,) its joint angles and finger opening at the waypoint
    spheres: SphereView | None  # at the ghost's waypoint, or the arm's (None: none to show)
    candidates: tuple[np.ndarray, np.ndarray] | None  # (others, chosen) segments, or None


@dataclass(frozen=True)
class PreviewDrawing:
    steps: int  # denoising steps in the preview
    step: StepDrawing
    sample: SampleDrawing
    energy_text: str
    timing_text: str


def picked_sample(preview: Preview, choice: str) -> int:
    """The sample to show and execute: `choice` ("1", "2", …) when the preview has it, else the
    lowest-energy one."""
    if choice.isdigit() and 1 <= int(choice) <= len(preview.chunks):
        return int(choice) - 1
    return preview.chosen


def step_drawing(preview: Preview, step: int, weighted: bool) -> StepDrawing:
    """Denoising step `step` (clamped to the preview's steps) of every sample."""
    k = int(np.clip(step, 0, len(preview.taus) - 1))
    guided = preview.guided_paths[k]  # (B, H, 3)
    per = guided.shape[1] - 1
    colours = np.repeat(SAMPLE_COLOURS[np.arange(len(guided)) % len(SAMPLE_COLOURS)], per, axis=0)
    start = guided.reshape(-1, 3)
    arrows = {  # the descent direction: where the term pushes
        name: (arrow_points(start, gradient[k]), term_colour(name))
        for name, gradient in preview.gradients.items()
    }
    return StepDrawing(
        step=k,
        guided=segments(guided),
        guided_colours=colours[:, None, :].repeat(2, 1),
        unguided=segments(preview.unguided_paths[k]),
        arrows=arrows,
        total=arrow_points(start, total_gradient(preview)[k]),
        plot=energy_plot(preview, step, weighted),
    )


def sample_drawing(
    preview: Preview, options: ViewOptions, arm_spheres: SphereView | None = None
) -> SampleDrawing:
    """The picked sample: its path, its ghost at the options' waypoint, the spheres where the
    options say (`arm_spheres`: the arm's as it stands), its best-of-N candidates."""
    picked = picked_sample(preview, options.sample)
    chunk = preview.chunks[picked]
    waypoint = int(min(options.waypoint, len(chunk))) - 1
    if options.spheres_at == SPHERES_AT[1]:
        spheres = arm_spheres
    else:
        spheres = ghost_sphere_view(preview, picked, waypoint)
    return SampleDrawing(
        picked=picked,
        chosen=segments(preview.final_paths[picked][None]),
        ghost=np.concatenate([chunk[waypoint, :7], [chunk[waypoint, 7]]]),
        spheres=spheres,
        candidates=candidate_segments(preview, picked),
    )


def energy_text(preview: Preview) -> str:
    """Each term's unweighted energy L at the last step, with λ·L, for the chosen sample."""
    lines = [
        f"{name}: {values[-1]:.3g} (λ·L {preview.weights.get(name, 0.0) * values[-1]:.3g})"
        for name, values in preview.energies.items()
    ]
    return "Energies L, unweighted (chosen sample, last step): " + (", ".join(lines) or "none")


def timing_text(preview: Preview) -> str:
    """What computing the preview cost: its sampling, and the policy's and guidance's parts."""
    t = preview.timings
    parts = ", ".join(f"{k} {t[k]:.0f}" for k in ("policy", "guidance") if k in t)
    return f"{t.get('sampling', 0.0):.0f} ms" + (f" ({parts})" if parts else "")


def preview_drawing(
    preview: Preview, options: ViewOptions, arm_spheres: SphereView | None = None
) -> PreviewDrawing:
    """Everything one preview shows under `options`."""
    return PreviewDrawing(
        steps=len(preview.taus),
        step=step_drawing(preview, options.step, options.weighted),
        sample=sample_drawing(preview, options, arm_spheres),
        energy_text=energy_text(preview),
        timing_text=timing_text(preview),
    )


def path_lines(session: Session) -> dict[str, tuple[np.ndarray, Colour]]:
    """The session's wrist paths: name -> ((M, 2, 3) segments, colour), the active one in its
    own colour. (The path being recorded or drawn is studio.app.live_line's.)"""
    return {
        name: (
            segments(np.array(track.positions)[None]),
            ACTIVE_PATH_COLOUR if name == session.active_path else PATH_COLOUR,
        )
        for name, track in session.paths.items()
    }
