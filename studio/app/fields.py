"""The studio's fields: attractors and repellers, their gizmos and markers, clicks on the cloud."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from energies.config import RepellerConfig
from studio.app.core import StudioCore
from studio.app.state import Attractor


def _vec3(p: Any) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


class FieldsMixin(StudioCore):
    click_mode: Any
    field_dropdown: Any
    field_size: Any
    field_orientation: Any
    drawing: list[np.ndarray] | None
    draw_height: Any  # the slider: world z of drawn points
    _gizmos: dict[str, Any]

    def _unique(self, stem: str) -> str:
        taken = {a.name for a in self.session.attractors} | {r.name for r in self.session.repellers}
        k = 1
        while f"{stem}{k}" in taken:
            k += 1
        return f"{stem}{k}"

    def add_attractor(self, position: tuple[float, float, float], sigma: float = 0.2) -> str:
        with self.lock:
            name = self._unique("attractor")
            attractors = (
                *self.session.attractors,
                Attractor(name, _vec3(position), sigma),
            )  # type: ignore[arg-type]
        self.edit(attractors=attractors)
        self._sync_fields()
        self.field_dropdown.value = name  # the σ slider edits the new field
        self._select_field()
        return name

    def add_repeller(self, centre: tuple[float, float, float], radius: float) -> str:
        with self.lock:
            name = self._unique("repeller")
            repellers = (
                *self.session.repellers,
                RepellerConfig(name, _vec3(centre), radius),
            )  # type: ignore[arg-type]
        self.edit(repellers=repellers)
        self._sync_fields()
        self.field_dropdown.value = name  # the radius slider edits the new field
        self._select_field()
        return name

    def move_field(self, name: str, position: tuple[float, float, float]) -> None:
        p = _vec3(position)
        with self.lock:
            attractors = tuple(
                replace(a, position=p) if a.name == name else a for a in self.session.attractors
            )
            repellers = tuple(
                replace(r, centre=p) if r.name == name else r for r in self.session.repellers
            )
        self.edit(attractors=attractors, repellers=repellers)  # type: ignore[arg-type]
        self._draw_field_markers()

    def resize_field(self, name: str, size: float) -> None:
        with self.lock:
            attractors = tuple(
                replace(a, sigma=size) if a.name == name else a for a in self.session.attractors
            )
            repellers = tuple(
                replace(r, radius=size) if r.name == name else r for r in self.session.repellers
            )
            if attractors == self.session.attractors and repellers == self.session.repellers:
                return
        self.edit(attractors=attractors, repellers=repellers)
        self._draw_field_markers()

    def _set_orientation(self) -> None:
        name, on = self.field_dropdown.value, bool(self.field_orientation.value)
        with self.lock:
            attractors = tuple(
                replace(a, orientation=on) if a.name == name else a for a in self.session.attractors
            )
            if attractors == self.session.attractors:
                return
        self.edit(attractors=attractors)

    def delete_field(self, name: str) -> None:
        with self.lock:
            attractors = tuple(a for a in self.session.attractors if a.name != name)
            repellers = tuple(r for r in self.session.repellers if r.name != name)
        self.edit(attractors=attractors, repellers=repellers)
        self._sync_fields()

    def _select_field(self) -> None:
        name = self.field_dropdown.value
        for a in self.session.attractors:
            if a.name == name:
                self.field_size.value = a.sigma
                self.field_orientation.value = a.orientation
        for r in self.session.repellers:
            if r.name == name:
                self.field_size.value = r.radius

    def _sync_fields(self) -> None:
        """One gizmo per field; gizmos of deleted fields go."""
        s = self.session
        wanted = {a.name: a.position for a in s.attractors} | {
            r.name: r.centre for r in s.repellers
        }
        for name in list(self._gizmos):
            if name not in wanted:
                self._gizmos.pop(name).remove()
                self.server.scene.remove_by_name(f"/fields/{name}/marker")
        for name, position in wanted.items():
            if name not in self._gizmos:
                gizmo = self.server.scene.add_transform_controls(
                    f"/fields/{name}", scale=0.12, disable_rotations=True, position=position
                )
                gizmo.on_update(self._gizmo_handler(name))
                self._gizmos[name] = gizmo
            else:
                self._gizmos[name].position = position
        self._draw_field_markers()
        self._refresh_gui()

    def _gizmo_handler(self, name: str) -> Any:
        def handler(event: Any) -> None:
            self.move_field(name, tuple(event.target.position))

        return handler

    def _draw_field_markers(self) -> None:
        for a in self.session.attractors:
            self.server.scene.add_icosphere(
                f"/fields/{a.name}/marker", radius=0.02, color=(60, 200, 90), opacity=0.9
            )
        for r in self.session.repellers:
            self.server.scene.add_icosphere(
                f"/fields/{r.name}/marker", radius=r.radius, color=(230, 60, 60), opacity=0.35
            )

    def _on_click(self, event: Any) -> None:
        if self.drawing is not None:  # a drawn point lies at the height slider's z
            self.draw_point(event.ray_origin, event.ray_direction)
            return
        mode = self.click_mode.value
        if mode == "does nothing":
            return
        hit = self._ray_hit(event)
        if hit is None:
            return
        if mode == "drops attractor":
            self.add_attractor(tuple(hit))
        elif mode == "drops repeller":
            self.add_repeller(tuple(hit), 0.05)
        elif mode == "marks relevant" and self.cloud_ids is not None and self.world is not None:
            body = int(self.cloud_ids[self._nearest_index(hit)])
            names = [n for n, b in self.world.bodies.items() if b == body]
            if names:
                self.mark_relevant(names[0])

    def draw_point(self, ray_origin: Any, ray_direction: Any) -> np.ndarray | None:
        """While drawing: the point where the click ray crosses the plane z = the height slider
        (so it lies under the cursor at that height), added to the path being drawn."""
        if self.drawing is None or ray_origin is None or ray_direction is None:
            return None
        origin, direction = np.asarray(ray_origin, float), np.asarray(ray_direction, float)
        if abs(direction[2]) < 1e-9:
            return None  # a ray parallel to the plane never meets it
        along = (float(self.draw_height.value) - origin[2]) / direction[2]
        if along <= 0:
            return None  # the plane lies behind the camera
        point = origin + along * direction
        self.drawing.append(point)
        self._draw_paths(extra=np.array(self.drawing))
        return point

    def _nearest_index(self, point: np.ndarray) -> int:
        return int(np.argmin(np.linalg.norm(self.cloud - point, axis=1)))

    def _ray_hit(self, event: Any) -> np.ndarray | None:
        """The cloud point nearest the click ray (within 2 cm of it), nearest the camera first."""
        if event.ray_origin is None or event.ray_direction is None or len(self.cloud) == 0:
            return None
        origin, direction = np.asarray(event.ray_origin), np.asarray(event.ray_direction)
        direction = direction / np.linalg.norm(direction)
        rel = self.cloud - origin
        along = rel @ direction
        off = np.linalg.norm(rel - along[:, None] * direction, axis=1)
        near = (off < 0.02) & (along > 0)
        if not near.any():
            return None
        index = np.flatnonzero(near)[np.argmin(along[near])]
        return self.cloud[index].astype(np.float64)
