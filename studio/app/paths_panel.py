"""The Wrist path folder: human wrist paths recorded by dragging a gizmo, drawn by clicks, imported
(a file, or a recording: the user's or a shipped one), edited, saved to the user's recordings
folder (studio.paths), and drawn as lines in the scene.

The panel owns the folder's handles and the path being recorded or drawn; it changes the
session's paths through the store.
"""

from __future__ import annotations

import re
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import viser

from energies.config import ConfigError
from studio import paths as data_paths
from studio.app.drawing import path_lines
from studio.app.hooks import Notify, Submit
from studio.app.inputs import guarded, on_number
from studio.app.live_line import LiveLine
from studio.app.ranges import DRAW_HEIGHT
from studio.app.state import Session, WristTrack
from studio.app.store import SessionStore
from studio.app.wrist_import import parse_wrist_file, resample, smooth
from studio.sim.world import World
from studio.wrist.path import WristPath
from studio.wrist.path import load as load_wrist_path
from studio.wrist.path import save as save_wrist_path

RECORD_HZ = 20.0  # wrist gizmo sampling rate while recording
NAME = re.compile(r"[A-Za-z0-9_.-]+")  # a recording's file name, without .json
NONE: str = "(none)"  # a dropdown's choice of nothing
LIVE = "/paths/_live"  # the path being recorded or drawn
RECORD_LABEL, DRAW_LABEL = "Record (drag the wrist gizmo)", "Draw (click points)"


class PathsPanel:
    def __init__(
        self,
        gui: viser.GuiApi,
        scene: viser.SceneApi,
        store: SessionStore,
        notify: Notify,
        submit: Submit,
        world: Callable[[], World | None],
        refresh_gui: Callable[[], None],
    ) -> None:
        """`submit`: runs a job on the worker; `world`: the worker's world (read there only);
        `refresh_gui`: puts the session into every folder's widgets (a path came or went)."""
        self.scene, self.store, self.notify = scene, store, notify
        self.submit, self.world, self.refresh_gui = submit, world, refresh_gui
        self.recording: list[tuple[float, np.ndarray]] | None = None  # (t, gizmo position)
        self.drawing: list[np.ndarray] | None = None  # the clicked points
        self.wrist_gizmo: viser.TransformControlsHandle | None = None  # while recording
        self._drawn: set[str] = set()  # the paths on screen
        self.live = LiveLine(scene, LIVE)  # the path being recorded or drawn, sent in pieces
        with gui.add_folder("Wrist path"):
            self.record_button = gui.add_button(RECORD_LABEL)
            self.draw_button = gui.add_button(DRAW_LABEL)
            self.draw_height = gui.add_slider(
                DRAW_HEIGHT.label,
                DRAW_HEIGHT.low,
                DRAW_HEIGHT.high,
                DRAW_HEIGHT.step,
                DRAW_HEIGHT.clamp(0.15),
            )
            self.path_upload = gui.add_upload_button("Import (.json/.csv/.npy)")
            self.recording_dropdown = gui.add_dropdown("From recordings/", (NONE,))
            self.load_recording_button = gui.add_button("Load recording")
            self.path_dropdown = gui.add_dropdown("Active path", (NONE,))
            self.smooth_button = gui.add_button("Smooth")
            self.resample_button = gui.add_button("Resample (1 cm)")
            self.path_name = gui.add_text("Save as", "wrist_path")
            self.save_path_button = gui.add_button("Save to recordings/")
            self.delete_path_button = gui.add_button("Delete path")
        g = self.notify
        self.record_button.on_click(guarded(g, "Record", lambda _: self.toggle_record()))
        self.draw_button.on_click(guarded(g, "Draw", lambda _: self.toggle_draw()))
        on_number(self.draw_height, g)
        self.path_upload.on_upload(guarded(g, "Import wrist path", lambda _: self._upload()))
        self.load_recording_button.on_click(
            guarded(
                g, "Load recording", lambda _: self.load_recording(self.recording_dropdown.value)
            )
        )
        self.path_dropdown.on_update(
            guarded(g, "Active path", lambda _: self.activate_path(self.path_dropdown.value))
        )
        self.smooth_button.on_click(guarded(g, "Smooth", lambda _: self.transform_path(smooth)))
        self.resample_button.on_click(
            guarded(g, "Resample", lambda _: self.transform_path(resample))
        )
        self.save_path_button.on_click(
            guarded(g, "Save path", lambda _: self._ignore(self.save_path(self.path_name.value)))
        )
        self.delete_path_button.on_click(
            guarded(g, "Delete path", lambda _: self.delete_path(self.path_dropdown.value))
        )

    @staticmethod
    def _ignore(_: object) -> None:
        """GUI callbacks return None; this drops a helper's return value."""

    # ------------------------------------------------------------------------- record, draw
    def toggle_record(self) -> None:
        """Start recording the wrist gizmo's positions; pressed again, keep them as a path."""
        if self.recording is None:
            self.recording = []
            self.record_button.label = "Stop recording"
            gizmo = self.scene.add_transform_controls(
                "/wrist", scale=0.15, disable_rotations=True, position=(0.4, 0.0, 0.4)
            )
            self.wrist_gizmo = gizmo
            start = time.perf_counter()

            def sample_gizmo() -> None:
                while (recording := self.recording) is not None:
                    position = np.array(gizmo.position)
                    recording.append((time.perf_counter() - start, position))
                    self.live.add(position)
                    time.sleep(1.0 / RECORD_HZ)

            threading.Thread(target=sample_gizmo, daemon=True).start()
            return
        samples, self.recording = self.recording, None
        self.record_button.label = RECORD_LABEL
        self.scene.remove_by_name("/wrist")
        self.live.clear()
        self._finish_recording(samples)

    def _finish_recording(self, samples: list[tuple[float, np.ndarray]]) -> None:
        # drop the samples where the gizmo stood still, so a recording is the motion only
        kept = [samples[0]] if samples else []
        for t, p in samples[1:]:
            if np.linalg.norm(p - kept[-1][1]) > 1e-4:
                kept.append((t, p))
        if len(kept) < 2:
            self.notify(
                "Path not kept", "a wrist path needs at least 2 distinct points", error=True
            )
            self.draw()
            return
        times = np.array([t for t, _ in kept])
        self.add_path(np.array([p for _, p in kept]), times - times[0])

    def toggle_draw(self) -> None:
        """Start drawing (each click on the scene adds a point); pressed again, keep the path."""
        if self.drawing is None:
            self.drawing = []
            self.draw_button.label = "Finish drawing"
            return
        points, self.drawing = self.drawing, None
        self.draw_button.label = DRAW_LABEL
        self.live.clear()
        if len(points) < 2:
            self.notify("Path not kept", "click at least 2 points to draw a path", error=True)
            self.draw()
            return
        self.add_path(np.array(points), None)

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
        self.live.add(point)
        return point

    # ------------------------------------------------------------------------- edits
    def add_path(
        self, positions: np.ndarray, timestamps: np.ndarray | None, name: str | None = None
    ) -> str:
        """`positions` (N, 3), with `timestamps` (N,) or none, as path `name` (default pathK),
        which becomes the active one."""
        with self.store.lock:
            session = self.store.session
            name = name or f"path{len(session.paths) + 1}"
            track = WristTrack(
                tuple(tuple(map(float, p)) for p in positions),  # type: ignore[misc]
                None if timestamps is None else tuple(float(t) for t in timestamps),
            )
            paths = {**session.paths, name: track}
        self.store.update(paths=paths, active_path=name)
        self.refresh_gui()
        self.draw()
        return name

    def _upload(self) -> None:
        file = self.path_upload.value
        try:
            path = parse_wrist_file(file.name, file.content)
        except (ValueError, ConfigError) as error:
            self.notify("Path not imported", str(error), error=True)
            return
        self.add_path(path.positions, path.timestamps, Path(file.name).stem)

    def recording_names(self) -> list[str]:
        """The user's and the shipped recordings (file names without .json)."""
        return data_paths.names("recordings")

    def load_recording(self, name: str) -> None:
        """Recording NAME (the user's, else the shipped one) becomes the active path (placed by its
        anchor, if it has one)."""
        found = data_paths.find("recordings", f"{name}.json")
        if name not in self.recording_names() or found is None:
            self.notify("Path not loaded", "choose a recording first", error=True)
            return
        try:
            path = load_wrist_path(found)
        except (ValueError, ConfigError) as error:
            self.notify("Path not loaded", str(error), error=True)
            return

        def place() -> None:  # on the worker, which owns the world the anchor stands in
            world = self.world()
            anchor = None
            if path.anchor is not None and world is not None and path.anchor in world.bodies:
                anchor = world.object_position(path.anchor)
            self.add_path(path.placed(anchor), path.timestamps, name)

        self.submit(place)

    def activate_path(self, name: str) -> None:
        """`name` guides as the demo path; "(none)" leaves the guidance without one."""
        session = self.store.session
        active = name if name in session.paths else None
        if active == session.active_path:
            return
        self.store.update(active_path=active)
        self.draw()

    def transform_path(self, how: Callable[[np.ndarray], np.ndarray]) -> None:
        """The active path's points through `how` (smooth, resample)."""
        session = self.store.session
        name = session.active_path
        if name is None:
            return
        positions = how(np.array(session.paths[name].positions))
        self.add_path(positions, None, name)  # resampled points lose their timestamps

    def save_path(self, name: str) -> Path | None:
        """The active path to the user's recordings as NAME.json; never over a recording."""
        session = self.store.session
        active = session.active_path
        if active is None:
            self.notify("Nothing to save", "no active wrist path", error=True)
            return None
        track = session.paths[active]
        if not NAME.fullmatch(name):
            self.notify(
                "Path not saved",
                f"{name!r} is not a file name: use letters, digits, '-', '_' and '.'",
                error=True,
            )
            return None
        target = data_paths.user_folder("recordings") / f"{name}.json"
        if target.exists() or name in self.recording_names():  # never over or before a recording
            self.notify(
                "Path not saved",
                f"a recording {name!r} exists already; choose another name in 'Save as'",
                error=True,
            )
            return None
        stamps = None if track.timestamps is None else np.array(track.timestamps)
        try:
            save_wrist_path(
                WristPath(np.array(track.positions), stamps, scene=session.scene), target
            )
        except FileExistsError:  # written by someone else in between
            self.notify("Path not saved", f"{target} appeared; try again", error=True)
            return None
        except ValueError as error:
            self.notify("Path not saved", str(error), error=True)
            return None
        self.notify("Saved", str(target))
        self.refresh_gui()  # the recordings dropdown lists it
        return target

    def delete_path(self, name: str) -> None:
        with self.store.lock:
            session = self.store.session
            paths = {k: v for k, v in session.paths.items() if k != name}
            active = session.active_path if session.active_path != name else None
        self.store.update(paths=paths, active_path=active)
        self.refresh_gui()
        self.draw()

    # ------------------------------------------------------------------------- GUI and scene
    def refresh(self, session: Session) -> None:
        """The dropdowns list the session's paths, the active one chosen, and the recordings."""
        self.path_dropdown.options = (NONE, *session.paths)
        active = session.active_path if session.active_path in session.paths else NONE
        if self.path_dropdown.value != active:
            self.path_dropdown.value = active
        self.recording_dropdown.options = (NONE, *self.recording_names())

    def draw(self) -> None:
        """The session's paths, the active one blue (the one being made is self.live's)."""
        lines = path_lines(self.store.session)
        for name, (segments, colour) in lines.items():
            self.scene.add_line_segments(f"/paths/{name}", segments, colour, thickness=0.004)
        for name in self._drawn - set(lines):
            self.scene.remove_by_name(f"/paths/{name}")
        self._drawn = set(lines)
