"""Point clouds as .ply files (written through open3d, atomically; read by our own reader, whole
or not at all, with errors that name the bad row).

Binary files store points as float64 and colours as uchar, so float32 points and uint8 colours
round-trip exactly; ASCII files (open3d prints six significant digits) keep about 1e-6 relative.
NaN or infinite points are rejected by default (`nonfinite="reject"`) or dropped
(`nonfinite="drop"`), on writing and on reading alike. Body ids are not stored.
A file without colours reads back black.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np

from energies.files import write_atomically
from studio.perception.cloud import Cloud
from studio.perception.open3d_import import o3d

NonFinite = Literal["reject", "drop"]
FORMATS = ("ascii", "binary_little_endian", "binary_big_endian")
SIZES = {
    "char": 1, "int8": 1, "uchar": 1, "uint8": 1, "short": 2, "int16": 2, "ushort": 2,
    "uint16": 2, "int": 4, "int32": 4, "uint": 4, "uint32": 4, "float": 4, "float32": 4,
    "double": 8, "float64": 8,
}  # fmt: skip
CODES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}  # fmt: skip
FLOATS = ("float", "float32", "double", "float64")
INT_RANGES = {
    kind: (int(np.iinfo(code).min), int(np.iinfo(code).max))
    for kind, code in CODES.items()
    if kind not in FLOATS
}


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


@dataclass(frozen=True)
class _Property:
    name: str
    kind: str  # a SIZES type, or "list"
    count: str = ""  # a list's count type
    item: str = ""  # a list's item type


@dataclass(frozen=True)
class _Element:
    name: str
    count: int
    properties: tuple[_Property, ...]


def _header(path: Path) -> tuple[str, list[_Element], int, int]:
    """(format, elements, offset of the data, lines up to end_header) of a .ply file."""
    with open(path, "rb") as f:
        if f.readline().rstrip(b"\r\n") != b"ply":
            raise PlyError(f"{path}: not a .ply file (it does not start with 'ply')")
        fmt, lines = "", 1
        elements: list[tuple[str, int, list[_Property]]] = []
        while True:
            raw = f.readline()
            lines += 1
            if not raw:
                raise PlyError(f"{path}: malformed .ply header (no 'end_header')")
            words = raw.decode("ascii", errors="replace").split()
            if not words or words[0] in ("comment", "obj_info"):
                continue
            if words[0] == "end_header":
                done = [_Element(name, n, tuple(props)) for name, n, props in elements]
                return fmt, done, f.tell(), lines
            if words[0] == "format" and len(words) == 3 and words[1] in FORMATS:
                fmt = words[1]
            elif words[0] == "element" and len(words) == 3 and words[2].isdigit():
                elements.append((words[1], int(words[2]), []))
            elif words[0] == "property" and elements and len(words) == 5 and words[1] == "list":
                if words[2] not in SIZES or words[3] not in SIZES:
                    raise PlyError(f"{path}: malformed .ply header line {raw.strip()!r}")
                elements[-1][2].append(_Property(words[4], "list", words[2], words[3]))
            elif words[0] == "property" and elements and len(words) == 3 and words[1] in SIZES:
                elements[-1][2].append(_Property(words[2], words[1]))
            elif words[0] == "property" and len(words) == 3:
                raise PlyError(f"{path}: malformed .ply header (type {words[1]!r})")
            else:
                raise PlyError(f"{path}: malformed .ply header line {raw.strip()!r}")


def _number(token: str, kind: str) -> float:
    """`token` as a value of the .ply type `kind`; ValueError when it is not one."""
    value = float(token)
    if kind in FLOATS:
        return value
    low, high = INT_RANGES[kind]
    if not (value.is_integer() and low <= value <= high):
        raise ValueError(f"{token} is not an integer in {kind}'s [{low}, {high}]")
    return value


def _is(token: str, kind: str) -> bool:
    try:
        _number(token, kind)
    except ValueError:
        return False
    return True


def _ascii_fast(element: _Element, lines: list[bytes]) -> np.ndarray | None:
    """The rows of a scalar-only element parsed by NumPy, or None where any row is not right
    (the row-by-row parse then finds the first bad one and names it)."""
    kinds = [p.kind for p in element.properties]
    if "list" in kinds or not lines:
        return None
    try:
        values = np.loadtxt(lines, dtype=np.float64, comments=None, ndmin=2)
    except ValueError:
        return None
    if values.shape != (len(lines), len(kinds)):
        return None
    for column, kind in enumerate(kinds):
        if kind not in FLOATS:
            low, high = INT_RANGES[kind]
            v = values[:, column]
            if not (np.all(v == np.round(v)) and np.all((v >= low) & (v <= high))):
                return None
    return values


def _ascii_rows(path: Path, element: _Element, rows: list[tuple[int, bytes]]) -> np.ndarray:
    """The element's rows (line number, text) parsed one by one: its scalar properties' values
    (N, P) float64 (list columns zero), or PlyError naming the first bad row's line and text."""
    values = np.zeros((element.count, len(element.properties)))
    for index, (number, line) in enumerate(rows):
        text = line.decode("ascii", errors="replace").strip()
        where = f"{path}: line {number} ({element.name} row {index + 1}: {text!r})"
        tokens = text.split()
        at = 0
        for p, prop in enumerate(element.properties):
            kinds = [prop.count] if prop.kind == "list" else [prop.kind]
            try:
                if prop.kind == "list":
                    n = int(_number(tokens[at], prop.count))
                    if at + 1 + n > len(tokens):
                        raise IndexError
                    kinds += [prop.item] * n
                numbers = [_number(tokens[at + k], kind) for k, kind in enumerate(kinds)]
            except IndexError:
                raise PlyError(f"{where}: too few values, {prop.name} is missing") from None
            except ValueError:
                k = next(k for k, kind in enumerate(kinds) if not _is(tokens[at + k], kind))
                raise PlyError(
                    f"{where}: {prop.name} is not a {kinds[k]}: {tokens[at + k]!r}"
                ) from None
            if prop.kind != "list":
                values[index, p] = numbers[0]
            at += len(kinds)
        if at != len(tokens):
            raise PlyError(f"{where}: {len(tokens) - at} more values than the header names")
    return values


def _ascii_vertices(path: Path, elements: list[_Element], offset: int, first: int) -> np.ndarray:
    """The vertex element's values (N, P) float64 of an ASCII file (P: its properties), every
    row of every element parsed; PlyError naming the first bad row (its line and its text).
    `first`: the line number of end_header."""
    with open(path, "rb") as f:
        f.seek(offset)
        lines = f.read().split(b"\n")
    rows = [(first + k, line) for k, line in enumerate(lines, start=1) if line.strip()]
    vertices: np.ndarray | None = None
    start = 0
    for element in elements:
        if start + element.count > len(rows):
            raise PlyError(
                f"{path}: truncated .ply ({max(0, len(rows) - start)} of {element.count} "
                f"{element.name} rows; the file ends there)"
            )
        mine = rows[start : start + element.count]
        values = _ascii_fast(element, [line for _, line in mine])
        if values is None:  # a bad row, or list properties: row by row
            values = _ascii_rows(path, element, mine)
        if element.name == "vertex" and vertices is None:
            vertices = values
        start += element.count
    if start < len(rows):
        number, line = rows[start]
        text = line.decode("ascii", errors="replace").strip()
        raise PlyError(f"{path}: line {number} ({text!r}): more rows than the header declares")
    assert vertices is not None  # read_ply checked that there is a vertex element
    return vertices


def _binary_vertices(path: Path, fmt: str, elements: list[_Element], offset: int) -> np.ndarray:
    """The vertex element's values (N, P) float64 of a binary file (P: its properties), every
    element walked; PlyError when the data ends before the header's rows do."""
    order = "<" if fmt == "binary_little_endian" else ">"
    data = path.read_bytes()[offset:]
    at = 0
    vertices: np.ndarray | None = None
    for element in elements:
        if any(p.kind == "list" for p in element.properties):
            for index in range(element.count):  # rows of varying length: walk them
                for prop in element.properties:
                    size = SIZES[prop.kind] if prop.kind != "list" else SIZES[prop.count]
                    if at + size > len(data):
                        raise PlyError(
                            f"{path}: truncated .ply ({element.name} row {index + 1} of "
                            f"{element.count} ends past the file's {len(data)} data bytes)"
                        )
                    if prop.kind == "list":
                        count = np.frombuffer(data, order + CODES[prop.count], 1, at)[0]
                        at += size + int(count) * SIZES[prop.item]
                    else:
                        at += size
            if at > len(data):
                raise PlyError(f"{path}: truncated .ply ({element.name} rows end past the data)")
            continue
        dtype = np.dtype(
            [(f"p{k}", order + CODES[p.kind]) for k, p in enumerate(element.properties)]
        )
        need = element.count * dtype.itemsize
        if at + need > len(data):
            have = max(0, len(data) - at) // max(dtype.itemsize, 1)
            raise PlyError(
                f"{path}: truncated .ply ({have} of {element.count} {element.name} rows: "
                f"{len(data)} data bytes, the header needs {at + need})"
            )
        if element.name == "vertex" and vertices is None:
            rows = np.frombuffer(data, dtype, element.count, at)
            vertices = np.stack(
                [rows[f"p{k}"].astype(np.float64) for k in range(len(element.properties))], 1
            )
        at += need
    assert vertices is not None  # read_ply checked that there is a vertex element
    return vertices


def read_ply(path: str | os.PathLike[str], nonfinite: NonFinite = "reject") -> Cloud:
    """Reads a point cloud (points float32, colours uint8, no body ids) from a .ply file.

    The reader is this module's own (not open3d's, which stops partway through a bad row and
    returns what it had not filled in): every value of every row is parsed, and a file that
    cannot be read whole is refused, naming its first bad row (its line and text, in ASCII).
    Colours are red, green, blue of the vertex element: uchar as they are, other integer types
    scaled from their range, floats from [0, 1].

    Raises FileNotFoundError for a missing file and PlyError for a malformed or truncated file,
    one without vertices or x/y/z, one with no points, or non-finite points (see `nonfinite`).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such point cloud file")
    fmt, elements, offset, header_lines = _header(path)
    if not fmt:
        raise PlyError(f"{path}: malformed .ply header (no valid 'format' line)")
    vertex = next((e for e in elements if e.name == "vertex"), None)
    names = [] if vertex is None else [p.name for p in vertex.properties]
    if vertex is None or not {"x", "y", "z"} <= set(names):
        raise PlyError(f"{path}: a point cloud .ply needs a vertex element with x, y, z")
    if vertex.count == 0:
        raise PlyError(f"{path}: the file holds no points")
    if any(p.kind == "list" for p in vertex.properties):
        raise PlyError(f"{path}: a vertex element with a list property is not a point cloud")
    if fmt == "ascii":
        values = _ascii_vertices(path, elements, offset, header_lines)
    else:
        values = _binary_vertices(path, fmt, elements, offset)
    points = values[:, [names.index(axis) for axis in "xyz"]]
    if {"red", "green", "blue"} <= set(names):
        colours = np.stack(
            [_colour(values, vertex, names.index(c)) for c in ("red", "green", "blue")], 1
        )
    else:
        colours = np.zeros((len(points), 3), dtype=np.uint8)
    cloud = Cloud(points.astype(np.float32), colours)
    cloud = _finite(cloud, nonfinite, path)
    if len(cloud) == 0:
        raise PlyError(f"{path}: no finite points")
    return cloud


def _colour(values: np.ndarray, vertex: _Element, column: int) -> np.ndarray:
    """One colour channel (N,) uint8 from its column of vertex values."""
    kind = vertex.properties[column].kind
    channel = values[:, column]
    if kind in FLOATS:
        scaled = np.nan_to_num(channel, nan=0.0) * 255.0
    else:
        scaled = channel * (255.0 / INT_RANGES[kind][1])
    return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)
