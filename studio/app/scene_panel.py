"""The Scene folder: which scene and seed, an uploaded cloud, the barrier shell and the field's
point sets on demand, and the task-relevant object whose points leave the collision field.

The panel owns the folder's handles; what a choice does (load a world, capture a cloud) is the
studio's, reached through the small SceneActions protocol.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import viser

from studio.app.clouds import LoadedCloud, load_cloud_bytes
from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.state import Session

NONE: str = "(none)"  # a dropdown's choice of nothing


class SceneActions(Protocol):
    def switch_scene(self, name: str, seed: int) -> None: ...
    def set_cloud(self, loaded: LoadedCloud) -> None: ...
    def choose_relevant(self, name: str) -> None: ...
    def redraw_shell(self) -> None: ...
    def redraw_field_points(self) -> None: ...


class ScenePanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        scenes: Sequence[str],
        session: Session,
        actions: SceneActions,
        notify: Notify,
    ) -> None:
        """`scenes`: the shipped scenes offered; `session`: the one the studio starts on."""
        self.notify = notify
        with gui.add_folder("Scene"):
            self.scene_dropdown = gui.add_dropdown(
                "Scene", tuple(scenes), initial_value=session.scene
            )
            self.seed_number = gui.add_number(
                "Scene seed",
                session.scene_seed,
                min=0,
                step=1,
                hint="the layout, and the rollout's sampling: omniguide eval --seed",
            )
            self.cloud_upload = gui.add_upload_button("Load cloud (.ply/.pcd)", icon=None)
            self.cloud_text = gui.add_markdown("Cloud: —")
            self.show_shell = gui.add_checkbox("Show barrier shell", False)
            self.show_field_points = gui.add_checkbox("Show repulsive/neutral points", False)
            self.relevant_dropdown = gui.add_dropdown(
                "Task-relevant object", (NONE,), hint="its points leave the collision field"
            )
        g = notify

        def switch(_: object) -> None:
            actions.switch_scene(self.scene_dropdown.value, int(self.seed_number.value))

        self.scene_dropdown.on_update(guarded(g, "Scene", switch))
        on_number(self.seed_number, g, switch)
        self.cloud_upload.on_upload(guarded(g, "Load cloud", lambda _: self._upload(actions)))
        self.show_shell.on_update(guarded(g, "Barrier shell", lambda _: actions.redraw_shell()))
        self.show_field_points.on_update(
            guarded(g, "Field points", lambda _: actions.redraw_field_points())
        )
        self.relevant_dropdown.on_update(
            guarded(
                g,
                "Task-relevant object",
                lambda _: actions.choose_relevant(self.relevant_dropdown.value),
            )
        )

    def _upload(self, actions: SceneActions) -> None:
        file = self.cloud_upload.value
        try:
            loaded = load_cloud_bytes(file.name, file.content)
        except ValueError as error:
            self.notify("Cloud not loaded", str(error), error=True)
            return
        actions.set_cloud(loaded)

    def show_cloud(self, count: int, shown: int, for_field: int) -> None:
        self.cloud_text.content = (
            f"Cloud: {count} points ({shown} shown, {for_field} for the field)"
        )

    def list_objects(self, objects: Sequence[str], marked: Sequence[str]) -> None:
        """The scene's objects to choose from, the first of `marked` among them chosen."""
        self.relevant_dropdown.options = (NONE, *objects)
        chosen = next((n for n in marked if n in objects), NONE)
        if self.relevant_dropdown.value != chosen:
            self.relevant_dropdown.value = chosen

    def mark(self, name: str) -> bool:
        """Chooses `name` in the dropdown (its on_update marks it); False when it was chosen."""
        if self.relevant_dropdown.value == name:
            return False
        self.relevant_dropdown.value = name
        return True

    def set_busy(self, busy: bool) -> None:
        """While the arm moves, the scene stays as it is."""
        self.scene_dropdown.disabled = busy
        self.seed_number.disabled = busy
