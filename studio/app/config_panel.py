"""The Config folder: the session's guidance config exported (a download), imported (an upload,
checked against the sliders' ranges) or saved beside the scene in the user's scenes folder.

The panel owns the folder's handles and replaces the session through the store on an import.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import viser

from energies.config import ConfigError, GuidanceConfig, from_json, save
from studio.app.hooks import Notify
from studio.app.inputs import guarded
from studio.app.state import range_problems
from studio.app.store import SessionStore
from studio.configs import CONFIG_DIR
from studio.paths import user_folder
from studio.sim.scene import GUIDANCE_SUFFIX


def describe(config: GuidanceConfig) -> str:
    """What a config holds, in a line: its terms with their weights, its repellers."""
    terms = [
        f"{t.kind}{'' if t.name == t.kind else f' {t.name!r}'} λ {t.weight:g}" for t in config.terms
    ]
    text = f"{len(terms)} term{'s' * (len(terms) != 1)}: {', '.join(terms) or 'none'}"
    if config.repellers:
        text += f"; {len(config.repellers)} repeller{'s' * (len(config.repellers) != 1)}"
    return text


class ConfigPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        store: SessionStore,
        notify: Notify,
        imported: Callable[[], None],
    ) -> None:
        """`imported`: shows an imported session (its fields, paths and widgets)."""
        self.store, self.notify, self.imported = store, notify, imported
        with gui.add_folder("Config"):
            self.export_button = gui.add_button("Export guidance config")
            self.import_upload = gui.add_upload_button("Import guidance config")
            self.save_beside_button = gui.add_button("Save config beside the scene")
        self.export_button.on_click(guarded(notify, "Export", self._export))
        self.import_upload.on_upload(guarded(notify, "Import", lambda _: self._import_upload()))
        self.save_beside_button.on_click(
            guarded(
                notify, "Save beside the scene", lambda _: self._ignore(self.save_beside_scene())
            )
        )

    @staticmethod
    def _ignore(_: object) -> None:
        """GUI callbacks return None; this drops a helper's return value."""

    def _export(self, event: Any) -> None:
        text = json.dumps(self.store.session.guidance_config().to_json(), indent=2) + "\n"
        if event.client is not None:
            event.client.send_file_download("guidance.json", text.encode(), save_immediately=True)

    def import_config_text(self, text: str, source: str) -> bool:
        """The config in `text` (from `source`) replaces the session's guidance; refused, with a
        notification, when it does not parse or the sliders could not show it."""
        try:
            # An upload has no folder: an "extends" names a shipped config.
            config = from_json(json.loads(text), source, CONFIG_DIR)
            with self.store.lock:
                session = self.store.session.with_config(config, source)
            problems = range_problems(session)  # what the sliders could not show
            if problems:
                raise ConfigError(
                    f"{source}: " + "; ".join(problems) + ". Edit the file to import it."
                )
        except json.JSONDecodeError as error:
            self.notify("Config not imported", f"{source}: not valid JSON ({error})", error=True)
            return False
        except ConfigError as error:
            self.notify("Config not imported", str(error), error=True)
            return False
        self.store.put(session)
        self.imported()
        self.notify("Config imported", f"{source}: {describe(config)}")
        return True

    def _import_upload(self) -> None:
        file = self.import_upload.value
        self.import_config_text(file.content.decode("utf-8", errors="replace"), file.name)

    def save_beside_scene(self) -> Path | None:
        """The guidance config beside the scene, in the user's scenes folder (studio.paths),
        never into the package and never over a file."""
        session = self.store.session
        target = user_folder("scenes") / f"{session.scene}{GUIDANCE_SUFFIX}"
        if target.exists():  # the user decides what to keep
            self.notify(
                "Config not saved",
                f"{target} exists already; rename or delete that file, then save again",
                error=True,
            )
            return None
        try:
            save(session.guidance_config(), target)
        except FileExistsError:  # written by someone else in between
            self.notify("Config not saved", f"{target} appeared meanwhile; try again", error=True)
            return None
        self.notify("Saved", str(target))
        return target
