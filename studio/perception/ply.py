"""Point clouds as .ply files (through open3d), written atomically, read with clear errors.

Binary files store points as float64 and colours as uchar, so float32 points and uint8 colours
round-trip exactly; ASCII files (open3d prints six significant digits) keep about 1e-6 relative.
NaN or infinite points are rejected by default (`nonfinite="reject"`) or dropped
(`nonfinite="drop"`), on writing and on reading alike. Body ids are not stored.
A file without colours reads back black.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Literal

import numpy as np

from energies.files import write_atomically
from studio.open3d_import import o3d
from studio.perception.cloud import Cloud

NonFinite = Literal["reject", "drop"]
FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2,
    "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip


class PlyError(ValueError):
    """A .ply file that is missing, malformed, empty, or holds non-finite points."""


def _finite(cloud: Cloud, nonfinite: NonFinite, path: Path) -> Cloud:
    finite = np.all(np.isfinite(cloud.points), axis=1)
    if finite.all():
        return cloud
    if nonfinite == "drop":
        return cloud.select(finite)
    raise PlyError(
        f"{path}: {int((~finite).sum())} of {len(cloud)} points are NaN or infinite "
        "(pass nonfinite='drop' to drop them)"
    )


def write_ply(
    path: str | os.PathLike[str],
    cloud: Cloud,
    binary: bool = True,
    overwrite: bool = False,
    nonfinite: NonFinite = "reject",
) -> Path:
    """Writes `cloud` to `path` atomically (energies.files.write_atomically); returns the path.

    Raises FileExistsError if `path` exists and `overwrite` is false, FileNotFoundError if its
    folder does not exist, PlyError for non-finite points (see `nonfinite`) or a cloud left empty.
    """
    path = Path(path)
    if path.suffix.lower() != ".ply":
        raise PlyError(f"{path}: a point cloud file must end in .ply")
    cloud = _finite(cloud, nonfinite, path)
    if len(cloud) == 0:
        raise PlyError(f"{path}: refusing to write a cloud with no points")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: no such folder {path.parent}")
    return write_atomically(path, _ply_bytes(cloud, binary, path), overwrite)


def _ply_bytes(cloud: Cloud, binary: bool = True, name: str | os.PathLike[str] = "cloud") -> bytes:
    """The .ply file's content for `cloud` (open3d writes it into a private folder)."""
    pcd = o3d.geometry.PointCloud()
    pcd.points = o3d.utility.Vector3dVector(np.asarray(cloud.points, dtype=np.float64))
    colours = np.asarray(cloud.colours)
    if colours.dtype != np.uint8:  # floats in [0, 1]
        colours = np.clip(np.rint(colours.astype(np.float64) * 255.0), 0, 255)
    pcd.colors = o3d.utility.Vector3dVector(colours.astype(np.float64) / 255.0)
    with tempfile.TemporaryDirectory(prefix="omniguide-ply-") as folder:
        scratch = Path(folder) / "cloud.ply"
        if not o3d.io.write_point_cloud(scratch, pcd, write_ascii=not binary):
            raise PlyError(f"{name}: open3d could not write the file")
        return scratch.read_bytes()


def _header(path: Path) -> tuple[str, list[tuple[str, int, list[tuple[str, str]]]], int]:
    """(format, [(element, count, [(property, type)])], offset of the data) of a .ply file."""
    with open(path, "rb") as f:
        if f.readline().rstrip(b"\r\n") != b"ply":
            raise PlyError(f"{path}: not a .ply file (it does not start with 'ply')")
        fmt = ""
        elements: list[tuple[str, int, list[tuple[str, str]]]] = []
        while True:
            raw = f.readline()
            if not raw:
                raise PlyError(f"{path}: malformed .ply header (no 'end_header')")
            words = raw.decode("ascii", errors="replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                return fmt, elements, f.tell()
            if words[0] == "format" and len(words) == 3 and words[1] in FORMATS:
                fmt = words[1]
            elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and elements and len(words) >= 3:
                kind = "list" if words[1] == "list" else words[1]
                if kind != "list" and kind not in SIZES:
                    raise PlyError(f"{path}: malformed .ply header (type {words[1]!r})")
                elements[-1][2].append((words[-1], kind))
            else:
                raise PlyError(f"{path}: malformed .ply header line {raw.strip()!r}")


def _check_body(path: Path, fmt: str, elements: list, offset: int) -> None:
    """Raises PlyError when the data after the header is shorter than the header promises."""
    if fmt != "ascii":
        if all(kind != "list" for _, _, props in elements for _, kind in props):
            need = sum(n * sum(SIZES[k] for _, k in props) for _, n, props in elements)
            have = path.stat().st_size - offset
            if have < need:
                raise PlyError(f"{path}: truncated .ply ({have} data bytes, header needs {need})")
        return
    with open(path, "rb") as f:
        f.seek(offset)
        lines = [line.split() for line in f.read().splitlines() if line.strip()]
    start = 0
    for name, count, props in elements:
        rows = lines[start : start + count]
        if len(rows) < count:
            raise PlyError(f"{path}: truncated .ply ({len(rows)} of {count} {name} rows)")
        if name == "vertex" and any(len(r) < len(props) for r in rows):
            raise PlyError(f"{path}: malformed .ply (a vertex row has too few values)")
        start += count


def read_ply(path: str | os.PathLike[str], nonfinite: NonFinite = "reject") -> Cloud:
    """Reads a point cloud (points float32, colours uint8, no body ids) from a .ply file.

    Raises FileNotFoundError for a missing file and PlyError for a malformed or truncated file,
    one without vertices or x/y/z, one with no points, or non-finite points (see `nonfinite`).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such point cloud file")
    fmt, elements, offset = _header(path)
    if not fmt:
        raise PlyError(f"{path}: malformed .ply header (no valid 'format' line)")
    vertex = next((e for e in elements if e[0] == "vertex"), None)
    if vertex is None or not {"x", "y", "z"} <= {p for p, _ in vertex[2]}:
        raise PlyError(f"{path}: a point cloud .ply needs a vertex element with x, y, z")
    if vertex[1] == 0:
        raise PlyError(f"{path}: the file holds no points")
    _check_body(path, fmt, elements, offset)
    pcd = o3d.io.read_point_cloud(path, format="ply")
    points = np.asarray(pcd.points)
    if len(points) != vertex[1]:
        raise PlyError(f"{path}: open3d read {len(points)} of {vertex[1]} points")
    if pcd.has_colors():
        colours = np.clip(np.rint(np.asarray(pcd.colors) * 255.0), 0, 255).astype(np.uint8)
    else:
        colours = np.zeros((len(points), 3), dtype=np.uint8)
    cloud = Cloud(points.astype(np.float32), colours)
    cloud = _finite(cloud, nonfinite, path)
    if len(cloud) == 0:
        raise PlyError(f"{path}: no finite points")
    return cloud
