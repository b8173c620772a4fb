"""The Wrist path from video folder: a camera file, then a video of the ArUco marker on the wrist
(studio.wrist.video); the recovered path joins the path list through the Wrist path panel, and
the folder says which frames lost the marker or were rejected as jumps.

The camera's world_from_camera must be in the studio's world frame (the scene's). Recovering a
video decodes every frame: it runs in the upload's callback (viser's thread pool), not on the
worker, so previews go on meanwhile.
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import viser

from energies.validation import ConfigError
from studio.app.hooks import Notify
from studio.app.inputs import guarded, on_number
from studio.app.paths_panel import PathsPanel
from studio.wrist import video_camera
from studio.wrist.video import Marker, VideoTrack, recover
from studio.wrist.video_camera import VideoCamera

NO_CAMERA = "Camera: none yet (upload its .json first)"


class VideoPanel:
    def __init__(self, gui: viser.GuiApi, paths: PathsPanel, notify: Notify) -> None:
        self.paths, self.notify = paths, notify
        self.camera: VideoCamera | None = None
        with gui.add_folder("Wrist path from video"):
            self.camera_upload = gui.add_upload_button("Camera file (.json)", mime_type=".json")
            self.camera_text = gui.add_markdown(NO_CAMERA)
            self.marker_size = gui.add_number(
                "Marker size (m)", 0.06, min=0.005, max=1.0, step=0.001
            )
            self.marker_id = gui.add_number("Marker id", 0, min=0, max=999, step=1)
            self.video_upload = gui.add_upload_button("Marker video", mime_type="video/*")
            self.report = gui.add_markdown("")
        for number in (self.marker_size, self.marker_id):
            on_number(number, notify)  # a typed value is clamped before a video is read with it
        camera, video = self.camera_upload, self.video_upload
        camera.on_upload(
            guarded(
                notify,
                "Camera file",
                lambda _: self.load_camera(camera.value.name, camera.value.content),
            )
        )
        video.on_upload(
            guarded(
                notify,
                "Marker video",
                lambda _: self._ignore(self.load_video(video.value.name, video.value.content)),
            )
        )

    @staticmethod
    def _ignore(_: object) -> None:
        """GUI callbacks return None; this drops a helper's return value."""

    def load_camera(self, name: str, content: bytes) -> None:
        """The camera file `name` (its bytes) becomes the camera the next videos are read with."""
        try:
            data = json.loads(content.decode("utf-8"))
            camera = video_camera.from_json(data, name)
        except UnicodeDecodeError:
            self.notify("Camera not loaded", f"{name}: not UTF-8 text", error=True)
            return
        except json.JSONDecodeError as error:
            self.notify("Camera not loaded", f"{name}: not valid JSON ({error.msg})", error=True)
            return
        except ConfigError as error:
            self.notify("Camera not loaded", str(error), error=True)
            return
        self.camera = camera
        self.camera_text.content = f"Camera: {name}, {camera.width}x{camera.height}"

    def load_video(self, name: str, content: bytes) -> VideoTrack | None:
        """The marker video `name` (its bytes) as a new path (named after the file); None, with
        a notification saying why, if no path came of it."""
        if self.camera is None:
            self.notify("Video not read", "upload the camera's .json file first", error=True)
            return None
        try:
            marker = Marker(float(self.marker_size.value), int(self.marker_id.value))
        except ValueError as error:
            self.notify("Video not read", str(error), error=True)
            return None
        with tempfile.TemporaryDirectory() as folder:  # OpenCV reads videos from files only
            video = Path(folder) / Path(name).name
            video.write_bytes(content)
            try:
                track = recover(video, self.camera, marker)
            except ValueError as error:  # named as the user named it, not by the copy's path
                self.notify("Video not read", str(error).replace(str(video), name), error=True)
                self.report.content = ""
                return None
        added = self.paths.add_path(track.path.positions, track.path.timestamps, Path(name).stem)
        self.report.content = f"{added}: {track.summary()}"
        self.notify("Path from video", f"{added}: {track.summary()}")
        return track
