"""`omniguide bench wrist-video`: the drawer recordings filmed as marker videos, then recovered.

For each shipped drawer recording (recordings/drawer_{top,bottom}.json) a marker video is
rendered (studio.bench.marker_video): a 6 cm marker worn at the recorded wrist point, its face
turned to a phone on a tripod beside the table and rocking as a wrist does, 1280x720 at 30 fps,
written as mp4v. `omniguide wrist-path` (the command itself) recovers each into the user's
recordings folder (DATA_DIR/recordings, which eval reads before the shipped one), and the
recovered path is compared with the recording at the kept frames' times. Running
`omniguide --data-dir DIR eval --task drawer` afterwards guides with the recovered demos.
"""

from __future__ import annotations

import json
import tempfile
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from studio import paths
from studio.bench import marker_video as mv
from studio.bench import run_and_report
from studio.wrist.path import WristPath
from studio.wrist.path import load as load_wrist_path

DRAWERS = ("top", "bottom")
FPS = 30.0
MARKER_SIZE = 0.06  # m
EYE = np.array([0.40, -0.70, 0.75])  # a phone on a tripod at the table's right, above it
LOOK_AT = np.array([0.42, 0.0, 0.30])


def truth_at(path: WristPath, times: np.ndarray) -> np.ndarray:
    """The recording's positions (T, 3) at `times` (s), linearly between its samples."""
    assert path.timestamps is not None
    return np.stack(
        [np.interp(times, path.timestamps, path.positions[:, i]) for i in range(3)], axis=1
    )


def film_and_recover(drawer: str, folder: Path, overwrite: bool) -> dict[str, Any]:
    from studio.cli import main as omniguide

    shipped = load_wrist_path(paths.recordings_dir() / f"drawer_{drawer}.json")
    assert shipped.timestamps is not None
    times = np.arange(0.0, float(shipped.timestamps[-1]) + 1e-9, 1.0 / FPS)
    truth = truth_at(shipped, times)
    cam = mv.camera(EYE, LOOK_AT)
    turns = mv.facing(cam, truth)
    video = folder / f"drawer_{drawer}.mp4"
    mv.write_video(video, cam, FPS, list(zip(turns, truth, strict=True)), MARKER_SIZE)
    camera_file = folder / "camera.json"
    if not camera_file.exists():
        camera_file.write_text(json.dumps(mv.camera_json(cam), indent=1) + "\n")
    out = paths.user_folder("recordings") / f"drawer_{drawer}.json"
    argv = [
        "wrist-path",
        str(video),
        "--camera",
        str(camera_file),
        "--marker-size",
        str(MARKER_SIZE),
        "--scene",
        "drawer",
        "--out",
        str(out),
    ]
    if omniguide(argv + (["--overwrite"] if overwrite else [])) != 0:
        raise ValueError(f"omniguide wrist-path failed on {video}")
    recovered = load_wrist_path(out)
    assert recovered.timestamps is not None
    # the marker is in the first frame, so the recovered clock (0 at the first kept frame) is
    # the video's
    kept = np.round(recovered.timestamps * FPS).astype(int)
    error = recovered.positions - truth[kept]
    return {
        "drawer": drawer,
        "frames": len(times),
        "kept": len(kept),
        "rms_m": float(np.sqrt((error**2).sum(axis=1).mean())),
        "max_m": float(np.linalg.norm(error, axis=1).max()),
        "anchor": recovered.anchor,
        "written": f"DATA_DIR/recordings/drawer_{drawer}.json",
    }


def run(overwrite: bool) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as folder:
        drawers = [film_and_recover(d, Path(folder), overwrite) for d in DRAWERS]
    return {
        "marker_size_m": MARKER_SIZE,
        "fps": FPS,
        "camera": {"eye": EYE.tolist(), "look_at": LOOK_AT.tolist(), "size": [1280, 720]},
        "drawers": drawers,
    }


def print_report(report: dict[str, Any]) -> None:
    for d in report["drawers"]:
        print(
            f"drawer_{d['drawer']}: {d['kept']} of {d['frames']} frames, RMS "
            f"{1000 * d['rms_m']:.2f} mm (max {1000 * d['max_m']:.2f} mm) against the shipped "
            f"recording; written to {d['written']}"
        )


def main(json_path: str | None, overwrite: bool) -> int:
    return run_and_report(partial(run, overwrite), print_report, json_path, overwrite)
