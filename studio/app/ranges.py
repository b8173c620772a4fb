"""The one table of the studio's slider ranges: the GUI builds its sliders from it, and the session
reader and the config import check values against it.

A value outside its range cannot be shown by a slider (viser refuses an initial value outside
[min, max]), so a saved session is clamped into range on reading and an import is refused.
The ranges cover every shipped config (studio/eval/configs/*.json: α is 60 in two of them).
"""

from __future__ import annotations

from dataclasses import dataclass

from studio.app.episodes import ROLLOUT_CHUNKS


@dataclass(frozen=True)
class Range:
    label: str  # the slider's label
    low: float
    high: float
    step: float
    integer: bool = False

    def contains(self, value: float) -> bool:
        return self.low <= value <= self.high

    def clamp(self, value: float) -> float | int:
        clamped = min(max(value, self.low), self.high)
        return int(round(clamped)) if self.integer else float(clamped)


# keyed by the Knobs field each slider edits
KNOB_RANGES: dict[str, Range] = {
    "collision_weight": Range("λ collision", 0.0, 100.0, 0.01),
    "attractor_weight": Range("λ attractor", 0.0, 20.0, 0.1),
    "orientation_weight": Range("λ orientation", 0.0, 2.0, 0.01),
    "demo_weight": Range("λ demo", 0.0, 5.0, 0.01),
    "barrier": Range("barrier d (m)", 0.01, 0.4, 0.01),
    "sigma_h": Range("σ_H (m)", 0.01, 0.3, 0.01),
    "clip": Range("clip α", 0.1, 100.0, 0.1),
    "steps": Range("steps", 1, 30, 1, integer=True),
    "candidates": Range("initial candidates N", 1, 32, 1, integer=True),
    # the preview's noise; the rollout's episode is the scene seed's, as eval's --seed
    "seed": Range("preview noise seed", 0, 999, 1, integer=True),
}
SAMPLES = Range("samples", 1, 16, 1, integer=True)
FIELD_SIZE = Range("σ_S / radius (m)", 0.01, 0.5, 0.01)  # an attractor's σ_S, a repeller's radius
DRAW_HEIGHT = Range("drawn point height z (m)", 0.0, 0.8, 0.01)  # world z of a drawn point
# re-plans of a studio rollout: up to (and by default) enough for the longest episode eval runs
ROLLOUT = Range("rollout chunks", 1, ROLLOUT_CHUNKS, 1, integer=True)
