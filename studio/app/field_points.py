"""Which cloud points repel, and which do not: the studio's view of the planner's neutral zones.

The colours are the reference viewer's: repulsive red, neutral yellow (around the hand), attractive
blue (within the target border of an attractor). The table top (below the field's floor) is the
support term's, so it is none of them.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from energies.config import FreezeConfig, NeutralConfig
from energies.zones import neutral_mask

REPULSIVE, NEUTRAL, ATTRACTIVE = (230, 40, 40), (240, 210, 30), (40, 90, 240)


@dataclass(frozen=True)
class FieldPoints:
    repulsive: np.ndarray  # (N, 3) what the field is built from
    neutral: np.ndarray  # (M, 3) within the gripper clearance sphere
    attractive: np.ndarray  # (K, 3) within the target border of an attractor
    hand: np.ndarray  # (3,) the grasp point
    hand_radius: float  # the clearance sphere's radius (open or closed gripper)


def split_cloud(
    cloud: np.ndarray,
    floor: float,
    hand: np.ndarray,
    closed: bool,
    neutral: NeutralConfig,
    targets: Sequence[np.ndarray],
) -> FieldPoints:
    points = cloud[cloud[:, 2] >= floor]
    radius = neutral.gripper_closed if closed else neutral.gripper_open
    near_hand = neutral_mask(points, hand, radius)
    near_target = np.zeros(len(points), dtype=bool)
    for at in targets:
        near_target |= neutral_mask(points, hand, 0.0, (at, at), neutral.target_border)
    return FieldPoints(
        repulsive=points[~(near_hand | near_target)],
        neutral=points[near_hand & ~near_target],
        attractive=points[near_target],
        hand=np.asarray(hand, dtype=np.float64),
        hand_radius=radius,
    )


def draw_field_points(
    scene: Any,
    view: FieldPoints | None,
    targets: Sequence[np.ndarray],
    freeze: FreezeConfig | None,
    visible: bool,
) -> None:
    """The three point sets, the gripper clearance sphere and each target's freeze zone."""
    scene.remove_by_name("/field")
    if not visible or view is None:
        return
    for name, points, colour in (
        ("repulsive", view.repulsive, REPULSIVE),
        ("neutral", view.neutral, NEUTRAL),
        ("attractive", view.attractive, ATTRACTIVE),
    ):
        scene.add_point_cloud(f"/field/{name}", points, colour, point_size=0.008)
    if view.hand_radius > 0:
        scene.add_icosphere(
            "/field/clearance", view.hand_radius, NEUTRAL, wireframe=True, position=view.hand
        )
    if freeze is not None:
        for i, at in enumerate(targets):
            scene.add_icosphere(
                f"/field/freeze/{i}", freeze.enter, ATTRACTIVE, wireframe=True, position=at
            )
