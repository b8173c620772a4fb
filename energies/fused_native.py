"""The fused step's CPU loops in C (energies/fused_kernel.c), called through ctypes.

At the step's size the NumPy path (energies/fused_numpy.py) is ~100 array operations of a few
microseconds each; the arithmetic itself is tens of microseconds. The kinematics (forward and
vector-Jacobian product) and the collision barrier are the bulk of those operations, so they run
here, one configuration and sphere at a time in double precision; the rest of the NumPy path
(the decoder, attractor and orientation terms, the weighted sums) stays as it is. The demo
path's monotonic alignment (energies/terms/demo_path.py align) is a loop here too: per waypoint
a few small array operations in NumPy, ~1 ms a chunk, ~10 µs in C. Built with
OpenMP, their loops over configurations and points run on torch.get_num_threads() threads, in
whichever thread calls them, with the same results on any number of them (each sum keeps its
order).

The library is built by `pip install` (setup.py) when a C compiler is there. Without it, or with
OMNIGUIDE_NATIVE=0 in the environment, `available()` is False and the NumPy loops run.
tests/energies/test_fused_numpy.py checks both against the torch path.
"""

from __future__ import annotations

import ctypes
import importlib.machinery
import os
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

Array = np.ndarray
_long, _double, _pointer = ctypes.c_long, ctypes.c_double, ctypes.c_void_p
# fused_kernel.c's scratch sizes: frames (and joints) of a tree, fields of one collision term
MAX_FRAMES = 64
MAX_FIELDS = 16
MAX_CLIP_WIDTH = 64  # the widest row clip_sum takes
_LONG = np.dtype(f"i{ctypes.sizeof(_long)}")  # the C side's `long` (8 bytes on Linux and macOS)


class Voxels(ctypes.Structure):
    """The C side's view of one VoxelDistanceField (see fused_kernel.c)."""

    _fields_ = [
        ("first", _double * 3),
        ("last", _double * 3),
        ("last_cell", _double * 3),
        ("voxel_size", _double),
        ("dims", _long * 3),
        ("cell_minimum", _pointer),
        ("values", _pointer),
        ("gradients", _pointer),
        ("is_double", ctypes.c_int),
    ]


def _find_library() -> Path | None:
    here = Path(__file__).resolve().parent
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        candidate = here / f"_fused_kernel{suffix}"
        if candidate.exists():
            return candidate
    return None


def _load() -> Any:
    if os.environ.get("OMNIGUIDE_NATIVE", "1") == "0":
        return None
    path = _find_library()
    if path is None:
        return None
    library = ctypes.CDLL(str(path))
    threads = ctypes.c_int
    library.fk_evaluate.argtypes = [_long] * 4 + [_pointer] * 10 + [threads]
    library.fk_vjp.argtypes = [_long] * 6 + [_pointer] * 12 + [threads]
    library.collision.argtypes = (
        [_long] * 3 + [_pointer, _long, _pointer, _long, _pointer, _long] + [_pointer] * 5
    ) + [_double, _double, _pointer, _pointer, _pointer, threads]
    library.align.argtypes = [_long] * 3 + [_pointer] * 3 + [_long, _double, ctypes.c_int]
    library.align.argtypes += [_pointer] * 2
    clip = [_long] * 3 + [_pointer] * 2 + [_double, ctypes.c_int, _pointer]
    library.clip_sum_float.argtypes = library.clip_sum_double.argtypes = clip
    library.built_with_openmp.argtypes = []
    functions = (library.fk_evaluate, library.fk_vjp, library.collision, library.align)
    for function in (*functions, library.clip_sum_float, library.clip_sum_double):
        function.restype = ctypes.c_int
    library.built_with_openmp.restype = ctypes.c_int
    return library


def _check(status: int) -> None:
    if status != 0:  # the callers keep to MAX_FRAMES and MAX_FIELDS, so this is a bug
        raise RuntimeError(f"energies/fused_kernel.c refused its input (status {status})")


_LIBRARY = _load()


def available() -> bool:
    """True when the C loops are built and not switched off."""
    return _LIBRARY is not None


def parallel_threads() -> int:
    """The threads a call of the C loops runs on: torch.get_num_threads() when they were built
    with OpenMP (so torch.set_num_threads sets both), else 1; 0 when they are not built."""
    if _LIBRARY is None:
        return 0
    return torch.get_num_threads() if _LIBRARY.built_with_openmp() else 1


def _double_array(a: Array) -> Array:
    return np.ascontiguousarray(a, dtype=np.float64)


def _address(a: Array | None) -> int | None:
    """The address of a C-contiguous array's first element (None: None). A ctypes view of a
    writable array costs a third of ndarray.ctypes.data (~1 µs against ~3; a step takes ~20)."""
    if a is None:
        return None
    if a.flags.writeable and a.nbytes > 0:  # an ndarray is a buffer; its stubs do not say so
        return ctypes.addressof(ctypes.c_char.from_buffer(cast(Any, a)))
    return a.ctypes.data


class NativeKinematics:
    """HostKinematics.evaluate and .vjp (same arguments and results) in C; built from one."""

    def __init__(self, host: Any) -> None:
        """host: a fused_numpy.HostKinematics (its tables are read once here)."""
        self.axis = host.axis  # HostStep reads the joint count from it
        frames = host.terms.shape[0]
        anchor = np.full(frames, -1, dtype=_LONG)
        sequence = [f for _, group in host.groups for f in group]
        for parent, group in host.groups:
            anchor[list(group)] = parent
        self.frames = frames
        self.anchor = anchor
        self.sequence = np.asarray(sequence, dtype=_LONG)
        self.frame_slot = host.frame_slot.astype(_LONG)
        self.terms = _double_array(host.terms)
        self.point_frame = host.point_frame.astype(_LONG)
        local = host.point_local
        self.local_points = _double_array(np.concatenate([local, np.ones_like(local[:, :1])], 1))
        self.moving = host.moving.astype(_LONG)
        self.joint_axis = _double_array(host.axis)
        self.revolute = _double_array(host.revolute_j)
        self.points_below = np.ascontiguousarray(host.points_below != 0, dtype=np.uint8)
        self.frame_below = np.ascontiguousarray(host.frame_below != 0, dtype=np.uint8)
        # the tables' addresses, once (reading .ctypes.data costs ~1.5 µs a time)
        tables = (self.frame_slot, self.anchor, self.sequence, self.terms, self.point_frame)
        self.evaluate_tables = [_address(a) for a in (*tables, self.local_points)]
        tables = (self.moving, self.joint_axis, self.revolute, self.points_below, self.frame_below)
        self.vjp_tables = [_address(a) for a in tables]

    @staticmethod
    def supports(host: Any) -> bool:
        """The C loops' assumptions: every local transform's bottom row (0, 0, 0, 1), at most
        MAX_FRAMES frames and joints (each point lies on one frame, as TreeKinematics holds it)."""
        terms = host.terms.reshape(host.terms.shape[0], 4, 4, 4)  # (F, term, row, column)
        bottom = terms[:, :, 3, :]
        unit = np.zeros_like(bottom)
        unit[:, 0, 3] = 1.0
        small = terms.shape[0] <= MAX_FRAMES and host.axis.shape[0] <= MAX_FRAMES
        return bool(np.array_equal(bottom, unit) and small)

    def evaluate(self, q: Array) -> tuple[Array, Array, Array]:
        dtype = q.dtype
        q = _double_array(q)
        n, joints = q.shape
        points = self.local_points.shape[0]
        rot = np.empty((n, self.frames, 3, 3))
        pos = np.empty((n, self.frames, 3))
        out = np.empty((n, 3, points))
        status = _LIBRARY.fk_evaluate(
            n, joints, self.frames, points, _address(q), *self.evaluate_tables,
            _address(rot), _address(pos), _address(out), torch.get_num_threads(),
        )  # fmt: skip
        _check(status)
        return rot.astype(dtype, copy=False), pos.astype(dtype, copy=False), out.astype(dtype)

    def vjp(
        self,
        rot: Array,
        pos: Array,
        points: Array,
        frame: int,
        grad_rot: Array | None,
        grad_pos: Array | None,
        grad_points: Array | None,
    ) -> Array:
        dtype = pos.dtype
        given = [g for g in (grad_rot, grad_pos, grad_points) if g is not None]
        count = given[0].shape[0]
        n = pos.shape[0]
        joints = self.moving.shape[0]
        rot, pos, points = _double_array(rot), _double_array(pos), _double_array(points)
        grads = [None if g is None else _double_array(g) for g in (grad_rot, grad_pos, grad_points)]
        out = np.empty((count, n, joints))
        status = _LIBRARY.fk_vjp(
            count, n, joints, self.frames, points.shape[2], frame,
            _address(rot), _address(pos), _address(points), *map(_address, grads),
            *self.vjp_tables, _address(out), torch.get_num_threads(),
        )  # fmt: skip
        _check(status)
        return out.astype(dtype, copy=False)


class CollisionConstants:
    """Per sphere (S,): radii, barrier, weights (None: 1) and reach, in float64; the barrier's
    floor and the distance where no field is."""

    def __init__(
        self,
        radii: Array,
        barrier: Array,
        weights: Array | None,
        reach: Array,
        floor: float,
        no_obstacle: float,
    ) -> None:
        self.arrays = [None if a is None else _double_array(a) for a in (radii, barrier, weights)]
        self.arrays.append(_double_array(reach))
        self.addresses = [_address(a) for a in self.arrays]
        self.floor, self.no_obstacle = float(floor), float(no_obstacle)


def voxels(field: Any) -> tuple[Voxels, list[Array]]:
    """The C view of a fused_numpy._HostVoxels, and the arrays it points into (keep them)."""
    arrays = [np.ascontiguousarray(a) for a in (field.cell_minimum, field.values, field.gradients)]
    is_double = int(arrays[1].dtype == np.float64)
    arrays = [a.astype(arrays[1].dtype, copy=False) for a in arrays]
    x, y, z = field.field.shape
    view = Voxels(
        (_double * 3)(*field.first[:, 0]),
        (_double * 3)(*field.last[:, 0]),
        (_double * 3)(*field.last_cell[:, 0]),
        float(field.voxel_size),
        (_long * 3)(x, y, z),
        *map(_address, arrays),
        is_double,
    )
    return view, arrays


class CollisionFields:
    """The fields of one collision term as the C loops take them: the grids (Voxels views),
    sphere repellers (K, 4: centre, radius) and planes (L,: heights), their addresses read once."""

    def __init__(self, grids: list[Voxels], spheres: Array, planes: Array) -> None:
        self.grids = (Voxels * len(grids))(*grids)
        self.spheres, self.planes = _double_array(spheres).reshape(-1, 4), _double_array(planes)
        self.arguments = (
            len(grids), ctypes.addressof(self.grids) if len(grids) else None,
            self.spheres.shape[0], _address(self.spheres),
            self.planes.shape[0], _address(self.planes),
        )  # fmt: skip


def collision(
    points: Array,
    spheres: int,
    per_batch: int,
    batch: int,
    fields: CollisionFields,
    constants: CollisionConstants,
    grad: bool,
    dtype: Any,
) -> tuple[Array, Array | None]:
    """_HostCollision's energy (B,) and slope (3, P) in `dtype` at points (3, P), float64 and
    C-contiguous, in C."""
    total = points.shape[1]
    # one block: the energy (B,), each point's energy (the loops' scratch) and the slope (3, P)
    block = np.empty(batch + total + (3 * total if grad else 0))
    block[:batch] = 0.0
    start, size = block.ctypes.data, block.itemsize
    status = _LIBRARY.collision(
        total, spheres, per_batch, _address(points), *fields.arguments,
        *constants.addresses, constants.floor, constants.no_obstacle,
        start + size * batch, start, start + size * (batch + total) if grad else None,
        torch.get_num_threads(),
    )  # fmt: skip
    _check(status)
    energy = block[:batch].astype(dtype, copy=False)
    if not grad:
        return energy, None
    return energy, block[batch + total :].reshape(3, total).astype(dtype)


def align(
    points: Array, path: Array, arc: Array, start: int, window: float | None, paper: bool
) -> tuple[Array, Array]:
    """demo_path.align's index (B, H) and matched (B, H) in C: points (B, H, 3), path (M, 3) and
    its arc length (M,), all float64 and C-contiguous."""
    batch, horizon = points.shape[:2]
    index = np.empty((batch, horizon), dtype=_LONG)
    matched = np.empty((batch, horizon), dtype=np.uint8)
    status = _LIBRARY.align(
        batch, horizon, path.shape[0], _address(points), _address(path), _address(arc),
        int(start), -1.0 if window is None else float(window), int(paper),
        _address(index), _address(matched),
    )  # fmt: skip
    _check(status)
    return index.astype(np.int64, copy=False), matched.view(bool)


def clip_sum(grads: Array, weights: Array, alpha: float, per_entry: bool) -> Array:
    """sampler._clipped_host's Σ_t weights[t] · clip(grads[t]) in C: grads (T, ..., D), float32
    or float64 and C-contiguous; weights (T,) float64. The same bits as the NumPy code."""
    width = grads.shape[-1]
    out = np.empty(grads.shape[1:], dtype=grads.dtype)
    clip = _LIBRARY.clip_sum_double if grads.dtype == np.float64 else _LIBRARY.clip_sum_float
    status = clip(
        grads.shape[0], out.size // width, width, _address(grads), _address(weights),
        float(alpha), int(per_entry), _address(out),
    )  # fmt: skip
    _check(status)
    return out
