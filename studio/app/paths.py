"""The studio's wrist paths: recorded by dragging a gizmo, drawn by clicks, imported (a file, or
a recording: the user's or a shipped one), edited, saved to the user's recordings folder
(studio.paths)."""

from __future__ import annotations

import re
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from energies.config import ConfigError
from studio import paths as data_paths
from studio.app.core import StudioCore
from studio.app.drawing import segments
from studio.app.state import WristTrack
from studio.app.wrist_import import parse_wrist_file
from studio.wrist_path import WristPath
from studio.wrist_path import load as load_wrist_path
from studio.wrist_path import save as save_wrist_path

RECORD_HZ = 20.0  # wrist gizmo sampling rate while recording
NAME = re.compile(r"[A-Za-z0-9_.-]+")  # a recording's file name, without .json


class PathsMixin(StudioCore):
    record_button: Any
    draw_button: Any
    path_upload: Any
    recording: list[tuple[float, np.ndarray]] | None
    drawing: list[np.ndarray] | None
    draw_height: Any
    wrist_gizmo: Any
    recording_dropdown: Any
    _drawn_paths: set[str]

    def _toggle_record(self) -> None:
        if self.recording is None:
            self.recording = []
            self.record_button.label = "Stop recording"
            gizmo = self.server.scene.add_transform_controls(
                "/wrist", scale=0.15, disable_rotations=True, position=(0.4, 0.0, 0.4)
            )
            self.wrist_gizmo = gizmo
            start = time.perf_counter()

            def sample_gizmo() -> None:
                while self.recording is not None:
                    self.recording.append((time.perf_counter() - start, np.array(gizmo.position)))
                    if len(self.recording) > 1:
                        self._draw_paths(extra=np.array([p for _, p in self.recording]))
                    time.sleep(1.0 / RECORD_HZ)

            threading.Thread(target=sample_gizmo, daemon=True).start()
            return
        samples, self.recording = self.recording, None
        self.record_button.label = "Record (drag the wrist gizmo)"
        self.server.scene.remove_by_name("/wrist")
        self._finish_path(samples)

    def _finish_path(self, samples: list[tuple[float, np.ndarray]]) -> None:
        # drop the samples where the gizmo stood still, so a recording is the motion only
        kept = [samples[0]] if samples else []
        for t, p in samples[1:]:
            if np.linalg.norm(p - kept[-1][1]) > 1e-4:
                kept.append((t, p))
        if len(kept) < 2:
            self.notify(
                "Path not kept", "a wrist path needs at least 2 distinct points", error=True
            )
            self._draw_paths()
            return
        times = np.array([t for t, _ in kept])
        self.add_path(np.array([p for _, p in kept]), times - times[0])

    def _toggle_draw(self) -> None:
        if self.drawing is None:
            self.drawing = []
            self.draw_button.label = "Finish drawing"
            return
        points, self.drawing = self.drawing, None
        self.draw_button.label = "Draw (click points)"
        if len(points) < 2:
            self.notify("Path not kept", "click at least 2 points to draw a path", error=True)
            self._draw_paths()
            return
        self.add_path(np.array(points), None)

    def add_path(
        self, positions: np.ndarray, timestamps: np.ndarray | None, name: str | None = None
    ) -> str:
        with self.lock:
            name = name or f"path{len(self.session.paths) + 1}"
            track = WristTrack(
                tuple(tuple(map(float, p)) for p in positions),  # type: ignore[misc]
                None if timestamps is None else tuple(float(t) for t in timestamps),
            )
            paths = {**self.session.paths, name: track}
        self.edit(paths=paths, active_path=name)
        self._refresh_gui()
        self._draw_paths()
        return name

    def _upload_path(self) -> None:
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
            world = self.world
            anchor = None
            if path.anchor is not None and world is not None and path.anchor in world.bodies:
                anchor = world.object_position(path.anchor)
            self.add_path(path.placed(anchor), path.timestamps, name)

        self._run(place)

    def activate_path(self, name: str) -> None:
        """`name` guides as the demo path; "(none)" leaves the guidance without one."""
        active = name if name in self.session.paths else None
        if active == self.session.active_path:
            return
        self.edit(active_path=active)
        self._draw_paths()

    def transform_path(self, how: Any) -> None:
        name = self.session.active_path
        if name is None:
            return
        positions = how(np.array(self.session.paths[name].positions))
        self.add_path(positions, None, name)  # resampled points lose their timestamps

    def save_path(self, name: str) -> Path | None:
        active = self.session.active_path
        if active is None:
            self.notify("Nothing to save", "no active wrist path", error=True)
            return None
        track = self.session.paths[active]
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
                WristPath(np.array(track.positions), stamps, scene=self.session.scene), target
            )
        except FileExistsError:  # written by someone else in between
            self.notify("Path not saved", f"{target} appeared; try again", error=True)
            return None
        except ValueError as error:
            self.notify("Path not saved", str(error), error=True)
            return None
        self.notify("Saved", str(target))
        self._refresh_gui()  # the recordings dropdown lists it
        return target

    def delete_path(self, name: str) -> None:
        with self.lock:
            paths = {k: v for k, v in self.session.paths.items() if k != name}
            active = self.session.active_path if self.session.active_path != name else None
        self.edit(paths=paths, active_path=active)
        self._refresh_gui()
        self._draw_paths()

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

    def _draw_paths(self, extra: np.ndarray | None = None) -> None:
        scene = self.server.scene
        for name, track in self.session.paths.items():
            points = np.array(track.positions)
            colour = (70, 120, 240) if name == self.session.active_path else (150, 160, 190)
            scene.add_line_segments(
                f"/paths/{name}", segments(points[None]), colour, thickness=0.004
            )
        for node in list(getattr(self, "_drawn_paths", set()) - set(self.session.paths)):
            scene.remove_by_name(f"/paths/{node}")
        self._drawn_paths = set(self.session.paths)
        if extra is not None and len(extra) > 1:
            scene.add_line_segments(
                "/paths/_live", segments(extra[None]), (250, 120, 200), thickness=0.005
            )
        else:
            scene.remove_by_name("/paths/_live")
