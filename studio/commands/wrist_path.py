"""`omniguide wrist-path`: a wrist path file from a marker video, or a camera's intrinsics from a
checkerboard video (--calibrate)."""

from __future__ import annotations

import argparse
from pathlib import Path


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The subcommand's options (no OpenCV import here: `omniguide --help` stays quick)."""
    parser.add_argument("video", nargs="?", metavar="VIDEO", help="a video of the wrist's marker")
    parser.add_argument(
        "--camera", metavar="CAMERA.json", type=Path, help="the camera that filmed VIDEO"
    )
    parser.add_argument(
        "--marker-size", type=float, metavar="METRES", help="the printed black square's edge"
    )
    parser.add_argument(
        "--out",
        required=True,
        type=Path,
        metavar="FILE.json",
        help="the wrist path to write (with --calibrate: the camera file's intrinsics part)",
    )
    parser.add_argument("--marker-id", type=int, default=0, help="the marker's id")
    parser.add_argument("--dictionary", default="DICT_4X4_50", help="the marker's ArUco dictionary")
    parser.add_argument(
        "--offset",
        type=float,
        nargs=3,
        default=(0.0, 0.0, 0.0),
        metavar=("X", "Y", "Z"),
        help="the wrist point from the marker's centre, in the marker's frame (metres; x right "
        "and y up in the printed marker, z out of its face; default: 0 0 0, the centre)",
    )
    parser.add_argument(
        "--scene",
        metavar="NAME",
        help="the scene filmed (its unrandomised layout, world frame as the camera's pose): the "
        "path is written for it and moves with its --anchor",
    )
    parser.add_argument(
        "--anchor",
        metavar="OBJECT",
        help="with --scene: the object the path moves with (default: the scene's task target; "
        "'none' for no anchor)",
    )
    parser.add_argument(
        "--smooth", type=int, default=0, metavar="N", help="moving average over N points (0: off)"
    )
    parser.add_argument(
        "--max-speed",
        type=float,
        metavar="M/S",
        help="a detection that needs a faster hand is rejected as a jump (default: a quick "
        "hand's top speed, studio.wrist.video.MAX_HAND_SPEED)",
    )
    parser.add_argument(
        "--calibrate",
        metavar="CHECKERBOARD_VIDEO",
        type=Path,
        help="instead: write the camera's intrinsics (width, height, intrinsics, distortion) "
        "from a video of a printed checkerboard to --out",
    )
    parser.add_argument(
        "--board",
        default="9x6",
        metavar="COLSxROWS",
        help="with --calibrate: the checkerboard's inner corners",
    )
    parser.add_argument(
        "--square", type=float, default=0.025, help="with --calibrate: a square's edge (metres)"
    )
    parser.add_argument("--overwrite", action="store_true", help="replace an existing --out")


def _board(text: str) -> tuple[int, int]:
    try:
        columns, rows = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise ValueError(f"--board: must be COLSxROWS inner corners (9x6), got {text!r}") from None
    return columns, rows


def _anchor(
    scene_name: str | None, anchor: str | None
) -> tuple[str, tuple[float, float, float]] | None:
    if scene_name is None:
        if anchor is not None:
            raise ValueError("--anchor needs --scene (the layout the object stood in)")
        return None
    from studio.sim.scene import load_named

    scene = load_named(scene_name)
    if anchor == "none":
        return None
    name = anchor or scene.task.target
    try:
        position = scene.object(name).position
    except KeyError:
        known = ", ".join(o.name for o in scene.objects)
        raise ValueError(
            f"--anchor: scene {scene_name!r} has no object {name!r} (it has {known})"
        ) from None
    return name, (float(position[0]), float(position[1]), float(position[2]))


def _calibrate(args: argparse.Namespace) -> int:
    from studio.wrist.camera_calibration import calibrate
    from studio.wrist.video_camera import intrinsics_json, save_intrinsics

    if args.video is not None:
        raise ValueError("--calibrate takes the checkerboard video; leave VIDEO out")
    if args.out.exists() and not args.overwrite:
        raise FileExistsError(f"{args.out}: exists; pass --overwrite to replace it")
    found = calibrate(args.calibrate, _board(args.board), args.square)
    document = intrinsics_json(found.width, found.height, found.camera_matrix, found.distortion)
    save_intrinsics(document, args.out, args.overwrite)
    print(
        f"wrote {args.out}: {found.width}x{found.height}, fx {document['intrinsics']['fx']:.1f}, "
        f"fy {document['intrinsics']['fy']:.1f}, from {found.views} views of {found.frames} "
        f"frames, reprojection RMS {found.reprojection_px:.2f} px; add world_from_camera (the "
        "camera's pose in the world) before using it"
    )
    return 0


def main(args: argparse.Namespace) -> int:
    if args.calibrate is not None:
        return _calibrate(args)
    missing = [
        flag
        for flag, value in (
            ("VIDEO", args.video),
            ("--camera", args.camera),
            ("--marker-size", args.marker_size),
        )
        if value is None
    ]
    if missing:
        raise ValueError(f"wrist-path needs {', '.join(missing)} (or --calibrate VIDEO)")
    from studio.wrist import path as wrist_path
    from studio.wrist import video_camera
    from studio.wrist.video import MAX_HAND_SPEED, Marker, recover

    if args.out.exists() and not args.overwrite:  # before the video's work, not after it
        raise FileExistsError(f"{args.out}: exists; pass --overwrite to replace it")
    camera = video_camera.load(args.camera)
    marker = Marker(args.marker_size, args.marker_id, args.dictionary, tuple(args.offset))
    anchor = _anchor(args.scene, args.anchor)
    speed = MAX_HAND_SPEED if args.max_speed is None else args.max_speed
    track = recover(args.video, camera, marker, speed, args.smooth, args.scene, anchor)
    wrist_path.save(track.path, args.out, args.overwrite)
    seconds = float(track.path.timestamps[-1]) if track.path.timestamps is not None else 0.0
    print(f"wrote {args.out}: {len(track.kept)} points over {seconds:.2f} s; {track.summary()}")
    return 0
