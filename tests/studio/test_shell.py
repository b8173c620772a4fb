"""The barrier shell's faces, against a sphere's analytic distance field."""

from __future__ import annotations

import numpy as np
import pytest

from studio.app.shell import barrier_shell


def _sphere_grid(spacing: float, radius: float):
    lower = np.array([-0.3, -0.25, -0.2])
    axes = [np.arange(lower[i], -lower[i] + 1e-9, spacing) for i in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    centre = np.array([0.01, -0.02, 0.015])  # off the grid's symmetry
    return np.linalg.norm(points - centre, axis=-1) - radius, lower, centre


def test_every_face_separates_an_inside_sample_from_an_outside_one_at_the_barrier():
    spacing, radius, barrier = 0.02, 0.05, 0.1
    distance, lower, centre = _sphere_grid(spacing, radius)
    shell = barrier_shell(distance, lower, spacing, barrier)
    assert len(shell.centres) > 200
    # a face centre is halfway between two samples: the field there is d within half a spacing
    gap = np.linalg.norm(shell.centres - centre, axis=1) - radius
    assert np.abs(gap - barrier).max() <= spacing / 2 + 1e-6
    # the two samples on either side of each face: one inside, one outside
    steps = np.abs(shell.vertices.reshape(-1, 4, 3) - shell.centres[:, None]).max(1) < 1e-6
    normal = steps.argmax(1)  # the axis along which the face's corners do not spread
    half = np.eye(3)[normal] * spacing / 2
    sides = [np.rint((shell.centres + s * half - lower) / spacing).astype(int) for s in (-1, 1)]
    inside = [distance[tuple(i.T)] < barrier for i in sides]
    assert np.all(inside[0] != inside[1])
    # and every crossing of the grid is a face: count them independently, axis by axis
    cut = distance < barrier
    crossings = sum(int((np.diff(cut.astype(int), axis=a) != 0).sum()) for a in range(3))
    assert len(shell.centres) == crossings


def test_the_mesh_is_two_triangles_per_square_face_of_the_grid_spacing():
    spacing = 0.025
    distance, lower, _ = _sphere_grid(spacing, 0.05)
    shell = barrier_shell(distance, lower, spacing, 0.08)
    assert shell.faces.shape == (2 * len(shell.centres), 3)
    assert shell.faces.max() == len(shell.vertices) - 1
    quads = shell.vertices.reshape(-1, 4, 3)
    sides = np.linalg.norm(np.roll(quads, -1, axis=1) - quads, axis=-1)
    np.testing.assert_allclose(sides, spacing, atol=1e-6)
    triangles = shell.vertices[shell.faces]
    area = 0.5 * np.linalg.norm(
        np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0]), axis=1
    )
    np.testing.assert_allclose(area, spacing**2 / 2, rtol=1e-4)


def test_no_crossing_no_faces_and_a_flat_grid_is_refused():
    shell = barrier_shell(np.ones((4, 4, 4)), np.zeros(3), 0.02, 0.5)
    assert shell.vertices.shape == (0, 3) and shell.faces.shape == (0, 3)
    with pytest.raises(ValueError, match="3-D grid"):
        barrier_shell(np.ones((4, 4)), np.zeros(3), 0.02, 0.5)
