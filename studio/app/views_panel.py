"""The Views folder: the reference viewer's views on demand, each drawn from studio.app.views.

Collision spheres, the total gradient, a distance-field slice and the best-of-N candidates are
hidden until asked for (the studio runs in software WebGL in many browsers); the energy plot's
weighted/unweighted switch sits here too. The panel owns its handles and draws into the scene;
the studio decides when (painter.py), and the slice's field query runs on its worker.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import trimesh

from studio.app.views import (
    AXES,
    GROUP_COLOURS,
    SPHERES_AT,
    TOTAL_COLOUR,
    Axis,
    FieldSlice,
    SphereView,
)

__all__ = ["CANDIDATES", "SLICE", "SPHERES", "SPHERES_AT", "TOTAL", "ViewsPanel"]
SPHERES, TOTAL, SLICE, CANDIDATES = (
    "/views/spheres",
    "/views/total_gradient",
    "/views/slice",
    "/views/candidates",
)


def _hex(colour: tuple[int, int, int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*colour)


class ViewsPanel:
    def __init__(self, gui: Any, lower: Sequence[float], upper: Sequence[float]) -> None:
        """`lower`, `upper`: the field's box, which the slice spans."""
        self.lower, self.upper = tuple(lower), tuple(upper)
        with gui.add_folder("Views"):
            self.show_spheres = gui.add_checkbox(
                "Show collision spheres", False, hint="the spheres the collision term reads"
            )
            self.spheres_at = gui.add_dropdown("Spheres at", SPHERES_AT)
            legend = ", ".join(
                f"<span style='color:{_hex(c)}'>{g}</span>" for g, c in GROUP_COLOURS.items()
            )
            self.spheres_legend = gui.add_markdown(f"Sphere groups: {legend}")
            self.show_total = gui.add_checkbox(
                "Show total gradient", False, hint="Σ λ·∇L, the sum of the terms' arrows (dark)"
            )
            self.plot_weighted = gui.add_checkbox(
                "Plot weighted λ·L", False, hint="the energy plot shows λ·L and their sum, else L"
            )
            self.show_slice = gui.add_checkbox("Show distance slice", False)
            self.slice_axis = gui.add_dropdown("Slice normal", AXES)
            low, high = self._bounds("z")
            self.slice_position = gui.add_slider(
                "slice at (m)", low, high, 0.01, float(np.clip(0.15, low, high))
            )
            self.slice_legend = gui.add_markdown("Slice: hidden")
            self.show_candidates = gui.add_checkbox(
                "Show best-of-N candidates", False, hint="initial-noise selection's clean estimates"
            )
            self.candidates_text = gui.add_markdown("Candidates: hidden")
        unit = trimesh.creation.icosphere(subdivisions=1)
        self._sphere_mesh = (np.asarray(unit.vertices), np.asarray(unit.faces))

    @property
    def axis(self) -> Axis:
        return self.slice_axis.value

    def _bounds(self, axis: Axis) -> tuple[float, float]:
        i = "xyz".index(axis)
        return float(self.lower[i]), float(self.upper[i])

    def set_box(self, lower: Sequence[float], upper: Sequence[float]) -> None:
        """The field's box changed (an import): the slice's slider follows."""
        self.lower, self.upper = tuple(lower), tuple(upper)
        self.fit_slider()

    def fit_slider(self) -> None:
        """The slider spans the box along the chosen normal, its value kept inside. The value is
        read after the bounds are set and written only when it lies outside them: a move made
        meanwhile (this runs on the worker) is never set back to an older value."""
        low, high = self._bounds(self.axis)
        if (self.slice_position.min, self.slice_position.max) != (low, high):
            self.slice_position.min, self.slice_position.max = low, high
        value = self.slice_position.value
        inside = float(np.clip(value, low, high))
        if inside != value:
            self.slice_position.value = inside

    # ------------------------------------------------------------------------- drawing
    def draw_spheres(self, scene: Any, view: SphereView | None) -> None:
        if not self.show_spheres.value or view is None:
            scene.remove_by_name(SPHERES)
            return
        vertices, faces = self._sphere_mesh
        count = len(view.radii)
        scene.add_batched_meshes_simple(
            SPHERES,
            vertices,
            faces,
            batched_wxyzs=np.tile([1.0, 0.0, 0.0, 0.0], (count, 1)),
            batched_positions=view.centres,
            batched_scales=view.radii,
            batched_colors=view.colours,
            opacity=0.75,
            cast_shadow=False,
            receive_shadow=False,
        )

    def draw_total(self, scene: Any, points: np.ndarray) -> None:
        """The total gradient's arrows (N, 2, 3), scaled as the terms' (drawing.step_drawing)."""
        if not self.show_total.value:
            scene.remove_by_name(TOTAL)
            return
        scene.add_arrows(
            TOTAL,
            points,
            TOTAL_COLOUR,
            shaft_radius=0.0025,
            head_radius=0.006,
            head_length=0.012,
        )
        longest = int(np.argmax(np.linalg.norm(points[:, 1] - points[:, 0], axis=1)))
        scene.add_label(f"{TOTAL}/label", "Σ λ·∇L (total)", position=points[longest, 1])

    def draw_slice(self, scene: Any, view: FieldSlice | None) -> None:
        if not self.show_slice.value or view is None:
            scene.remove_by_name(SLICE)
            self.slice_legend.content = "Slice: hidden"
            return
        near = view.distance < view.top  # beyond 2d the barrier is far out of reach: left out,
        # so the slice does not hide the scene below it
        scene.add_point_cloud(SLICE, view.points[near], view.colours[near], point_size=view.spacing)
        closest = float(view.distance.min()) if len(view.distance) else float("nan")
        self.slice_legend.content = (
            f"Slice {self.axis} = {self.slice_position.value:.2f} m: distance 0 m (dark purple) "
            f"to {view.top:.2f} m (yellow), twice the barrier d; farther points left out; "
            f"closest here {closest:.3f} m"
        )

    def draw_candidates(
        self, scene: Any, segments: tuple[np.ndarray, np.ndarray] | None, sample: int
    ) -> None:
        if not self.show_candidates.value or segments is None:
            scene.remove_by_name(CANDIDATES)
            off = self.show_candidates.value and segments is None
            self.candidates_text.content = (
                "Candidates: initial-noise selection is off (Guidance folder)"
                if off
                else "Candidates: hidden"
            )
            return
        others, chosen = segments
        scene.add_line_segments(f"{CANDIDATES}/others", others, (190, 190, 200), thickness=0.002)
        scene.add_line_segments(f"{CANDIDATES}/chosen", chosen, (255, 110, 0), thickness=0.006)
        count = len(others) // max(1, len(chosen)) + 1
        self.candidates_text.content = (
            f"Candidates of sample {sample + 1}: {count} clean estimates (grey), the lowest-energy "
            "one (orange) started the guided pass"
        )
