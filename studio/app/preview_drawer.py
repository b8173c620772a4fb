"""What each control redraws of the latest preview: the Watch, Views and Execute folders' options
read as ViewOptions, the drawing computed from the preview (drawing.py, views.py) and pushed to
the scene (painter.py); also the distance-field slice and the barrier shell.

The drawer holds no preview: it asks for the latest one (and the arm's spheres, the field, the
session) each time it draws, so a slider and the worker always draw the same state.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import viser

from studio.app.drawing import (
    SPHERES_AT,
    ViewOptions,
    picked_sample,
    preview_drawing,
    sample_drawing,
    step_drawing,
)
from studio.app.execute_panel import ExecutePanel
from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.painter import PreviewPainter
from studio.app.preview import Preview
from studio.app.shell import ShellMesh
from studio.app.state import Session
from studio.app.views import SphereView, energy_plot, field_slice
from studio.app.views_panel import ViewsPanel
from studio.app.watch_panel import WatchPanel


class PreviewDrawer:
    def __init__(
        self,
        server: viser.ViserServer,
        painter: PreviewPainter,
        panels: tuple[WatchPanel, ViewsPanel, ExecutePanel],
        preview: Callable[[], Preview | None],
        arm_spheres: Callable[[], SphereView | None],
        field: Callable[[], Any],
        session: Callable[[], Session],
    ) -> None:
        """`preview`, `arm_spheres`, `field`, `session`: the latest preview, the arm's collision
        spheres as it stands, the last preview's field as the views query it (CPU points in, CPU
        distances out; None before the first) and the session."""
        self.server, self.painter = server, painter
        self.watch, self.views, self.execution = panels
        self.preview, self.arm_spheres, self.field, self.session = (
            preview,
            arm_spheres,
            field,
            session,
        )

    def options(self) -> ViewOptions:
        """How the Watch, Views and Execute folders say a preview is shown."""
        return ViewOptions(
            step=int(self.watch.step_slider.value),
            sample=self.execution.sample_dropdown.value,
            waypoint=int(self.watch.ghost_slider.value),
            weighted=bool(self.views.plot_weighted.value),
            spheres_at=self.views.spheres_at.value,
        )

    def picked(self, preview: Preview) -> int:
        """The sample to show and execute: the one chosen in the GUI, else the lowest energy."""
        return picked_sample(preview, self.execution.sample_dropdown.value)

    def draw(self, preview: Preview) -> None:
        """All of `preview`'s drawing, sent as one update."""
        with self.painter.lock, self.server.atomic():
            self.painter.paint(preview_drawing(preview, self.options(), self.arm_spheres()))

    def step(self) -> None:
        with self.painter.lock:  # the step slider and the worker both draw
            preview = self.preview()
            if preview is not None:
                options = self.options()
                self.painter.paint_step(step_drawing(preview, options.step, options.weighted))

    def ghost(self) -> None:
        """The picked sample's arm at one waypoint of its path (the slider walks along it)."""
        preview = self.preview()
        if preview is None:
            return
        options = self.options()
        sample = sample_drawing(preview, options, self.arm_spheres())
        with self.painter.lock:
            self.painter.paint_ghost(sample)
            if options.spheres_at == SPHERES_AT[0]:
                self.painter.paint_spheres(sample.spheres)

    def spheres(self) -> None:
        """The collision spheres at the ghost's pose (the picked sample's waypoint) or the arm's."""
        preview, options, arm = self.preview(), self.options(), self.arm_spheres()
        if preview is not None:
            spheres = sample_drawing(preview, options, arm).spheres
        else:
            spheres = arm if options.spheres_at == SPHERES_AT[1] else None
        self.painter.paint_spheres(spheres)

    def energy_plot(self) -> None:
        """The energy plot, weighted or not, with its marker at the step slider's step."""
        preview = self.preview()
        if preview is not None:
            options = self.options()
            self.painter.paint_plot(energy_plot(preview, options.step, options.weighted))

    def candidates(self) -> None:
        preview = self.preview()
        if preview is not None:
            self.painter.paint_candidates(sample_drawing(preview, self.options()))

    def slice(self) -> None:
        """The field's slice (it queries the field: on the worker)."""
        view = None
        field = self.field()
        session = self.session()
        box = session.field
        self.views.set_box(box.lower, box.upper)  # an import may have changed it; fits the slider
        if self.views.show_slice.value and field is not None:
            top = 2.0 * session.knobs.barrier
            position = float(self.views.slice_position.value)
            view = field_slice(field, box.lower, box.upper, self.views.axis, position, top)
        with self.painter.lock:
            self.views.draw_slice(self.server.scene, view)

    def shell(self, shell: ShellMesh | None) -> None:
        """The barrier shell, translucent; none drawn for None or an empty shell."""
        if shell is None or len(shell.faces) == 0:
            self.server.scene.remove_by_name("/shell")
            return
        self.server.scene.add_mesh_simple(
            "/shell",
            shell.vertices,
            shell.faces,
            color=(255, 150, 0),
            opacity=0.25,
            side="double",
            cast_shadow=False,
            receive_shadow=False,
        )

    def wire(self, request_slice: Callable[[], None], notify: Notify) -> None:
        """The Views folder's controls redraw what they change (the slice: `request_slice`);
        `notify`: what failed, a typed value clamped."""
        v, g = self.views, notify
        v.show_spheres.on_update(guarded(g, "Collision spheres", lambda _: self.spheres()))
        v.spheres_at.on_update(guarded(g, "Spheres at", lambda _: self.spheres()))
        v.show_total.on_update(guarded(g, "Total gradient", lambda _: self.step()))
        v.plot_weighted.on_update(guarded(g, "Energy plot", lambda _: self.energy_plot()))
        v.show_slice.on_update(guarded(g, "Distance slice", lambda _: request_slice()))
        v.slice_axis.on_update(guarded(g, "Slice normal", lambda _: request_slice()))
        on_number(v.slice_position, g, lambda _: request_slice())
        v.show_candidates.on_update(guarded(g, "Candidates", lambda _: self.candidates()))
