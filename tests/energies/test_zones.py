"""Neutral points and the freeze zone on hand-built clouds."""

from __future__ import annotations

import numpy as np
import pytest

from energies.zones import FreezeZone, box_distance, neutral_mask


def test_points_near_the_hand_and_the_target_are_neutral():
    ee = np.array([0.5, 0.0, 0.2])
    target = (np.array([0.6, 0.1, 0.0]), np.array([0.65, 0.15, 0.05]))
    points = np.array(
        [
            [0.5, 0.0, 0.249],  # 4.9 cm above the hand: inside the 5 cm sphere
            [0.5, 0.0, 0.251],  # 5.1 cm: outside
            [0.62, 0.12, 0.02],  # inside the target's box
            [0.69, 0.12, 0.02],  # 4 cm beyond its x face: within the 5 cm border
            [0.71, 0.12, 0.02],  # 6 cm beyond: repels
            [0.0, 0.0, 0.0],  # far from both
        ]
    )
    mask = neutral_mask(points, ee, 0.05, target, 0.05)
    assert mask.tolist() == [True, False, True, True, False, False]
    # Closed gripper, 10 cm: the second point joins; no target border: only the hand's sphere.
    assert neutral_mask(points, ee, 0.10).tolist() == [True, True, False, False, False, False]
    assert not neutral_mask(points, ee, 0.0).any()


def test_box_distance_is_zero_inside_and_euclidean_outside():
    lower, upper = np.zeros(3), np.ones(3)
    assert box_distance(np.array([0.5, 0.5, 0.5]), lower, upper) == 0.0
    assert box_distance(np.array([1.3, 1.4, 0.5]), lower, upper) == pytest.approx(0.5)


def test_freeze_zone_stops_inside_enter_and_restarts_beyond_exit():
    zone = FreezeZone(enter=0.10, exit=0.15)
    states = [zone.update(d) for d in (0.30, 0.12, 0.09, 0.12, 0.149, None, 0.151, 0.12, 0.05)]
    assert states == [False, False, True, True, True, True, False, False, True]


def test_freeze_zone_rejects_exit_below_enter():
    with pytest.raises(ValueError, match="enter <= exit"):
        FreezeZone(enter=0.2, exit=0.1)
