"""The Fields folder: attractors and repellers, their gizmos and markers in the scene.

The panel owns the folder's handles and the gizmos; it changes the fields through the session
store. What a click on the cloud does (its dropdown lives here) is the studio's to decide, since
a click may also draw a wrist path or mark an object (app.py).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import viser

from energies.config import RepellerConfig
from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.ranges import FIELD_SIZE
from studio.app.state import Attractor, Session
from studio.app.store import SessionStore

NONE: str = "(none)"  # a dropdown's choice of nothing
CLICK_MODES = ("does nothing", "drops attractor", "drops repeller", "marks relevant")
ATTRACTOR_COLOUR = (60, 200, 90)
REPELLER_COLOUR = (230, 60, 60)


def _vec3(p: Any) -> tuple[float, float, float]:
    return (float(p[0]), float(p[1]), float(p[2]))


def ray_hit(cloud: np.ndarray, origin: Any, direction: Any, width: float = 0.02) -> int | None:
    """The index of the point of `cloud` (N, 3) nearest the camera among those within `width`
    of the ray from `origin` along `direction`; None when no point lies that close to it."""
    if origin is None or direction is None or len(cloud) == 0:
        return None
    o, d = np.asarray(origin, np.float64), np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    rel = cloud - o
    along = rel @ d
    off = np.linalg.norm(rel - along[:, None] * d, axis=1)
    near = (off < width) & (along > 0)
    if not near.any():
        return None
    return int(np.flatnonzero(near)[np.argmin(along[near])])


class FieldsPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        store: SessionStore,
        refresh_gui: Callable[[], None],
        notify: Notify,
    ) -> None:
        """`refresh_gui`: puts the session into every folder's widgets (a field came or went);
        `notify`: what failed, or a typed size clamped into its range."""
        self.scene, self.store, self.refresh_gui = scene, store, refresh_gui
        self.notify = notify
        self._gizmos: dict[str, viser.TransformControlsHandle] = {}
        with gui.add_folder("Fields"):
            self.add_attractor_button = gui.add_button("Add attractor")
            self.add_repeller_button = gui.add_button("Add repeller")
            self.click_mode = gui.add_dropdown("Click on the cloud", CLICK_MODES)
            self.field_dropdown = gui.add_dropdown("Selected field", (NONE,))
            self.field_size = gui.add_slider(
                FIELD_SIZE.label, FIELD_SIZE.low, FIELD_SIZE.high, FIELD_SIZE.step, 0.1
            )
            self.field_orientation = gui.add_checkbox("Approach orientation", False)
            self.delete_field_button = gui.add_button("Delete field")
        self.add_attractor_button.on_click(
            guarded(
                notify, "Add attractor", lambda _: self._ignore(self.add_attractor((0.5, 0, 0.15)))
            )
        )
        self.add_repeller_button.on_click(
            guarded(
                notify,
                "Add repeller",
                lambda _: self._ignore(self.add_repeller((0.45, 0, 0.3), 0.05)),
            )
        )
        self.field_dropdown.on_update(
            guarded(notify, "Selected field", lambda _: self.select_field())
        )
        on_number(
            self.field_size,
            notify,
            lambda _: self.resize_field(self.field_dropdown.value, float(self.field_size.value)),
        )
        self.field_orientation.on_update(
            guarded(notify, "Approach orientation", lambda _: self.set_orientation())
        )
        self.delete_field_button.on_click(
            guarded(notify, "Delete field", lambda _: self.delete_field(self.field_dropdown.value))
        )

    @staticmethod
    def _ignore(_: object) -> None:
        """GUI callbacks return None; this drops a helper's return value."""

    def _unique(self, session: Session, stem: str) -> str:
        taken = {a.name for a in session.attractors} | {r.name for r in session.repellers}
        k = 1
        while f"{stem}{k}" in taken:
            k += 1
        return f"{stem}{k}"

    # ------------------------------------------------------------------------- edits
    def add_attractor(self, position: tuple[float, float, float], sigma: float = 0.2) -> str:
        with self.store.lock:
            session = self.store.session
            name = self._unique(session, "attractor")
            attractors = (*session.attractors, Attractor(name, _vec3(position), sigma))
        self.store.update(attractors=attractors)
        self._select_new(name)
        return name

    def add_repeller(self, centre: tuple[float, float, float], radius: float) -> str:
        with self.store.lock:
            session = self.store.session
            name = self._unique(session, "repeller")
            repellers = (*session.repellers, RepellerConfig(name, _vec3(centre), radius))
        self.store.update(repellers=repellers)
        self._select_new(name)
        return name

    def _select_new(self, name: str) -> None:
        """Shows a field just added, selected, so the size slider (σ or radius) edits it."""
        self.sync()
        self.field_dropdown.value = name
        self.select_field()

    def move_field(self, name: str, position: tuple[float, float, float]) -> None:
        p = _vec3(position)
        with self.store.lock:
            session = self.store.session
            attractors = tuple(
                replace(a, position=p) if a.name == name else a for a in session.attractors
            )
            repellers = tuple(
                replace(r, centre=p) if r.name == name else r for r in session.repellers
            )
        self.store.update(attractors=attractors, repellers=repellers)
        self.draw_markers()

    def resize_field(self, name: str, size: float) -> None:
        with self.store.lock:
            session = self.store.session
            attractors = tuple(
                replace(a, sigma=size) if a.name == name else a for a in session.attractors
            )
            repellers = tuple(
                replace(r, radius=size) if r.name == name else r for r in session.repellers
            )
            if attractors == session.attractors and repellers == session.repellers:
                return
        self.store.update(attractors=attractors, repellers=repellers)
        self.draw_markers()

    def set_orientation(self) -> None:
        name, on = self.field_dropdown.value, bool(self.field_orientation.value)
        with self.store.lock:
            session = self.store.session
            attractors = tuple(
                replace(a, orientation=on) if a.name == name else a for a in session.attractors
            )
            if attractors == session.attractors:
                return
        self.store.update(attractors=attractors)

    def delete_field(self, name: str) -> None:
        with self.store.lock:
            session = self.store.session
            attractors = tuple(a for a in session.attractors if a.name != name)
            repellers = tuple(r for r in session.repellers if r.name != name)
        self.store.update(attractors=attractors, repellers=repellers)
        self.sync()

    def select_field(self) -> None:
        """The size slider and the orientation switch show the selected field's."""
        name = self.field_dropdown.value
        session = self.store.session
        for a in session.attractors:
            if a.name == name:
                self.field_size.value = a.sigma
                self.field_orientation.value = a.orientation
        for r in session.repellers:
            if r.name == name:
                self.field_size.value = r.radius

    # ------------------------------------------------------------------------- GUI and scene
    def refresh(self, session: Session) -> None:
        """The dropdown lists the session's fields."""
        names = tuple(a.name for a in session.attractors) + tuple(r.name for r in session.repellers)
        self.field_dropdown.options = names or (NONE,)

    def sync(self) -> None:
        """One gizmo per field; gizmos of deleted fields go; then every folder's widgets."""
        s = self.store.session
        wanted = {a.name: a.position for a in s.attractors} | {
            r.name: r.centre for r in s.repellers
        }
        for name in list(self._gizmos):
            if name not in wanted:
                self._gizmos.pop(name).remove()
                self.scene.remove_by_name(f"/fields/{name}/marker")
        for name, position in wanted.items():
            if name not in self._gizmos:
                gizmo = self.scene.add_transform_controls(
                    f"/fields/{name}", scale=0.12, disable_rotations=True, position=position
                )
                gizmo.on_update(guarded(self.notify, f"Moving {name}", self._gizmo_handler(name)))
                self._gizmos[name] = gizmo
            else:
                self._gizmos[name].position = position
        self.draw_markers()
        self.refresh_gui()

    def _gizmo_handler(self, name: str) -> Callable[[Any], None]:
        def handler(event: Any) -> None:
            self.move_field(name, tuple(event.target.position))

        return handler

    def draw_markers(self) -> None:
        session = self.store.session
        for a in session.attractors:
            self.scene.add_icosphere(
                f"/fields/{a.name}/marker", radius=0.02, color=ATTRACTOR_COLOUR, opacity=0.9
            )
        for r in session.repellers:
            self.scene.add_icosphere(
                f"/fields/{r.name}/marker", radius=r.radius, color=REPELLER_COLOUR, opacity=0.35
            )
