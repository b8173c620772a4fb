"""Where guidance lets the hand in: neutral points and the freeze zone (the paper's reference code).

Neutral points never repel: cloud points near the end effector (a gripper clearance sphere,
larger while the gripper is closed and holding something) and points within a border of the
target's box, so the barrier does not push the hand off what it must grasp. The freeze zone turns
guidance off once the end effector is within `enter` metres of the target and back on only beyond
`exit` metres (hysteresis), so the policy makes the last approach and the grasp it was trained on.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def box_distance(point: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> float:
    """Distance (m) from a point (3,) to an axis-aligned box; 0 inside."""
    outside = np.maximum(np.maximum(lower - point, point - upper), 0.0)
    return float(np.linalg.norm(outside))


def neutral_mask(
    points: np.ndarray,
    ee: np.ndarray,
    gripper_radius: float,
    target_box: tuple[np.ndarray, np.ndarray] | None = None,
    target_border: float = 0.0,
) -> np.ndarray:
    """(N,) bool: the points (N, 3) that must not repel: within `gripper_radius` of the end
    effector `ee` (3,), or within `target_border` of the target's box (lower, upper)."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    mask = np.zeros(len(points), dtype=bool)
    if gripper_radius > 0:
        mask |= np.linalg.norm(points - np.asarray(ee, dtype=np.float64), axis=1) <= gripper_radius
    if target_box is not None and target_border > 0:
        lower, upper = (np.asarray(c, dtype=np.float64) for c in target_box)
        outside = np.maximum(np.maximum(lower - points, points - upper), 0.0)
        mask |= np.linalg.norm(outside, axis=1) <= target_border
    return mask


@dataclass
class FreezeZone:
    """Guidance on or off with hysteresis: off once distance < enter, on again once > exit."""

    enter: float = 0.10
    exit: float = 0.15
    frozen: bool = False

    def __post_init__(self) -> None:
        if not 0 < self.enter <= self.exit:
            raise ValueError(
                f"FreezeZone needs 0 < enter <= exit metres, got enter={self.enter}, "
                f"exit={self.exit}"
            )

    def update(self, distance: float | None) -> bool:
        """The new state for the end effector's distance to the target (None: no target seen,
        which leaves the state as it was)."""
        if distance is not None:
            if self.frozen and distance > self.exit:
                self.frozen = False
            elif not self.frozen and distance < self.enter:
                self.frozen = True
        return self.frozen
