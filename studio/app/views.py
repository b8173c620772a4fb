"""The reference viewer's views as pure functions: preview data in, arrays and colours out.

- collision spheres at one pose, coloured by sphere group (energies.terms.SPHERE_GROUPS);
- the total gradient Σ λ_i ∇L_i beside each term's, as descent arrows scaled like the terms';
- a slice of the distance field: a plane across one axis, its points coloured by distance;
- the energy plot's series, weighted (λ·L) or unweighted (L), with a marker at the current step;
- the best-of-N initial-noise candidates' paths, the chosen one apart.

Nothing here touches viser; the Views panel (views_panel.py) draws what these return.
Units: metres; world frame, z up.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
import torch

from energies.robot import Panda
from energies.terms.collision import group_of_link
from studio.app.preview import Preview

Axis = Literal["x", "y", "z"]
AXES: tuple[Axis, ...] = ("z", "x", "y")  # the slice's normal, the horizontal plane first
SPHERES_AT = ("ghost waypoint", "current arm")  # where the collision spheres are shown
ARROW_SCALE = 0.02  # metres of arrow per unit of gradient, before the cap
ARROW_MAX = 0.08  # the longest arrow (m)
TERM_COLOURS = {"collision": (230, 60, 60), "attractor": (60, 200, 90), "demo": (70, 120, 240)}
GROUP_COLOURS: dict[str, tuple[int, int, int]] = {
    "fingers": (240, 80, 200),
    "hand": (250, 150, 30),
    "wrist": (60, 190, 80),
    "arm": (70, 130, 250),
}
TOTAL_COLOUR = (25, 25, 25)  # the total gradient's arrows (the terms have red, green, blue, gold)
# viridis at five stops: dark purple (0 m) to yellow (the top of the range and beyond)
COLOUR_STOPS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float64
)


def term_colour(name: str) -> tuple[int, int, int]:
    """A term's colour in the arrows and the energy plot."""
    if name == "collision":
        return TERM_COLOURS["collision"]
    if name.startswith("demo"):
        return TERM_COLOURS["demo"]
    if name.endswith(":orientation"):
        return (240, 190, 40)
    return TERM_COLOURS["attractor"]


# ----------------------------------------------------------------------------- collision spheres
@dataclass(frozen=True)
class SphereView:
    centres: np.ndarray  # (S, 3) world frame
    radii: np.ndarray  # (S,)
    groups: tuple[str, ...]  # (S,) the sphere group of each
    colours: np.ndarray  # (S, 3) uint8, the group's colour


def sphere_view(centres: np.ndarray, radii: np.ndarray, sphere_links: Sequence[str]) -> SphereView:
    """Spheres (S, 3) with radii (S,) on `sphere_links` (Panda.sphere_links order)."""
    groups = tuple(group_of_link(link) for link in sphere_links)
    colours = np.array([GROUP_COLOURS[g] for g in groups], dtype=np.uint8).reshape(-1, 3)
    return SphereView(
        np.asarray(centres, np.float64), np.asarray(radii, np.float64), groups, colours
    )


def arm_sphere_view(robot: Panda, q: np.ndarray, finger: float) -> SphereView:
    """The spheres at joint angles q (7,) and finger opening (m per finger)."""
    with torch.no_grad():
        state = robot.forward(
            torch.as_tensor(q, dtype=robot.dtype)[None],
            torch.tensor([finger], dtype=robot.dtype),
        )
    return sphere_view(
        state.sphere_centres[0].double().numpy(),
        robot.sphere_radii.double().numpy(),
        robot.sphere_links,
    )


def ghost_sphere_view(preview: Preview, sample: int, waypoint: int) -> SphereView | None:
    """The spheres of one guided sample at one waypoint (0-based), as the decoder placed them."""
    if preview.final_spheres is None or preview.sphere_radii is None or not preview.sphere_links:
        return None
    return sphere_view(
        preview.final_spheres[sample, waypoint], preview.sphere_radii, preview.sphere_links
    )


# ----------------------------------------------------------------------------- gradients
def total_gradient(preview: Preview) -> np.ndarray:
    """(K, B, H, 3) Σ over terms of ∇(λ_i L_i) at the waypoints: what moves the sample."""
    shape = preview.guided_paths.shape
    total = np.zeros(shape, dtype=np.float64)
    for gradient in preview.gradients.values():
        total += gradient
    return total


def arrow_points(start: np.ndarray, gradient: np.ndarray) -> np.ndarray:
    """(N, 2, 3) arrows from `start` (N, 3) along the descent direction −gradient (N, 3):
    ARROW_SCALE metres per unit of gradient, at most ARROW_MAX long."""
    g = -np.asarray(gradient, np.float64).reshape(-1, 3)
    length = np.linalg.norm(g, axis=1, keepdims=True)
    scaled = g * np.minimum(ARROW_SCALE, ARROW_MAX / np.maximum(length, 1e-12))
    start = np.asarray(start, np.float64).reshape(-1, 3)
    return np.stack([start, start + scaled], axis=1)


# ----------------------------------------------------------------------------- field slice
@dataclass(frozen=True)
class FieldSlice:
    points: np.ndarray  # (N, 3) grid points on the plane
    distance: np.ndarray  # (N,) the field's distance there (m)
    colours: np.ndarray  # (N, 3) uint8, distance_colours(distance, top)
    top: float  # the distance (m) at the top of the colour map
    spacing: float  # the grid's spacing (m)


def distance_colours(distance: np.ndarray, top: float) -> np.ndarray:
    """(N,) distances -> (N, 3) uint8 viridis colours over [0, top]; beyond top, the top colour."""
    t = np.clip(np.asarray(distance, np.float64) / top, 0.0, 1.0) * (len(COLOUR_STOPS) - 1)
    stops = np.arange(len(COLOUR_STOPS))
    channels = [np.interp(t, stops, COLOUR_STOPS[:, c]) for c in range(3)]
    return np.round(np.stack(channels, axis=-1)).astype(np.uint8)


def slice_points(
    lower: Sequence[float], upper: Sequence[float], axis: Axis, position: float, spacing: float
) -> np.ndarray:
    """(N, 3) grid over the box [lower, upper] on the plane <axis> = position."""
    index = "xyz".index(axis)
    lo, hi = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    others = [i for i in range(3) if i != index]
    ticks = [np.arange(lo[i], hi[i] + spacing / 2, spacing) for i in others]
    a, b = np.meshgrid(*ticks, indexing="ij")
    points = np.empty((a.size, 3))
    points[:, others[0]], points[:, others[1]] = a.ravel(), b.ravel()
    points[:, index] = position
    return points


def field_slice(
    field: Any,
    lower: Sequence[float],
    upper: Sequence[float],
    axis: Axis,
    position: float,
    top: float,
    spacing: float = 0.01,
) -> FieldSlice:
    """The field's distance on the plane <axis> = position across the field's box."""
    points = slice_points(lower, upper, axis, position, spacing)
    with torch.no_grad():
        distance = field(torch.from_numpy(points.astype(np.float32))).double().numpy()
    return FieldSlice(points, distance, distance_colours(distance, top), top, spacing)


# ----------------------------------------------------------------------------- energy plot
MARKER_SCALE = "marker"  # the marker's own y scale, fixed to [0, 1]: it spans the plot's height
PLOT_SCALES: dict[str, Any] = {
    "x": {"time": False},
    MARKER_SCALE: {"auto": False, "range": [0.0, 1.0]},
}


@dataclass(frozen=True)
class EnergyPlot:
    data: tuple[np.ndarray, ...]  # x (steps, the current one twice), then one array per series
    series: tuple[dict[str, Any], ...]  # uPlot series, the x series first, the marker last
    title: str


def energy_plot(preview: Preview, step: int, weighted: bool) -> EnergyPlot:
    """The chosen sample's energy per denoising step: L_i (unweighted) or λ_i·L_i with their sum
    (weighted), and a vertical marker at `step` across the plot's height.

    uPlot shares one x array among the series, so the marker is a segment between two points at
    x = step: the current step appears twice in x (every other series repeats its value there,
    which draws nothing) and the marker is NaN elsewhere (no line). The marker has its own fixed
    scale (PLOT_SCALES) from 0 to 1: NaN in a series on the energies' scale blanks the plot."""
    steps = len(preview.taus)
    k = int(np.clip(step, 0, steps - 1))
    order = np.r_[np.arange(k + 1), k, np.arange(k + 1, steps)]
    mark = "λ·L" if weighted else "L"
    curves: list[tuple[dict[str, Any], np.ndarray]] = []
    for name, values in preview.energies.items():
        plotted = values * preview.weights.get(name, 0.0) if weighted else values
        r, g, b = term_colour(name)
        curves.append(({"label": f"{name} {mark}", "stroke": f"#{r:02x}{g:02x}{b:02x}"}, plotted))
    if weighted and curves:
        total = np.sum([values for _, values in curves], axis=0)
        curves.append(({"label": "total Σ λ·L", "stroke": "#191919", "width": 2}, total))
    if not curves:
        curves.append(({"label": "energy", "stroke": "gray"}, np.zeros(steps)))
    marker = np.full(steps + 1, np.nan)
    marker[k], marker[k + 1] = 0.0, 1.0
    data = (
        order.astype(np.float64),
        *(np.asarray(values, np.float64)[order] for _, values in curves),
        marker,
    )
    series = (
        {"label": "step"},
        *(config for config, _ in curves),
        {
            "label": f"step {k}",
            "stroke": "#000000",
            "width": 1,
            "dash": [4, 4],
            "scale": MARKER_SCALE,
            "points": {"show": False},
        },
    )
    kind = "weighted energy λ·L" if weighted else "unweighted energy L"
    return EnergyPlot(data, series, f"chosen sample's {kind} per step (dashed: step {k})")


# ----------------------------------------------------------------------------- best-of-N
def chosen_candidate(preview: Preview, sample: int) -> int | None:
    """The candidate the selection kept for `sample` (lowest energy), None without selection."""
    if preview.candidate_energies is None:
        return None
    energy = np.nan_to_num(preview.candidate_energies[sample], nan=np.inf)
    return int(np.argmin(energy))


def candidate_segments(preview: Preview, sample: int) -> tuple[np.ndarray, np.ndarray] | None:
    """(the other candidates' segments (M, 2, 3), the chosen one's (H − 1, 2, 3)) of one sample's
    initial-noise candidates, each the clean estimate selection scored; None without selection."""
    best = chosen_candidate(preview, sample)
    if best is None or preview.candidate_paths is None:
        return None
    paths = preview.candidate_paths[sample]  # (N, H, 3)
    others = np.delete(paths, best, axis=0)
    polylines = np.stack([others[:, :-1], others[:, 1:]], axis=2).reshape(-1, 2, 3)
    chosen = np.stack([paths[best, :-1], paths[best, 1:]], axis=1)
    return polylines, chosen
