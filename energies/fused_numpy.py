"""The fused guidance step's CPU path: the same mathematics as energies/fused.py, in NumPy.

At the step's size (B·H = 128 configurations, 61 spheres) a torch operation costs ~20 µs of
dispatch and the step is ~100 of them; a NumPy operation on the same small arrays costs 1-3 µs.
So on the CPU the step reads zero-copy views of the tensors (Tensor.numpy()), computes there and
hands torch tensors of the same dtype back (torch.from_numpy); the torch code in fused.py stays
the path for other devices. tests/energies/test_fused.py compares the two paths (1e-12 in
float64) and both with autograd.

Voxel fields interpolate trilinearly from the grids themselves (eight gathers of the point grid,
as grid_sample and the corner table do), so this path needs neither a table nor grid_sample.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np
import torch
from torch import Tensor

from energies import fused_native
from energies.decoders import JointPositionDecoder
from energies.field import NO_OBSTACLE_DISTANCE, SphereRepeller, VoxelDistanceField
from energies.guidance import Guidance
from energies.kinematics import TreeKinematics
from energies.robot import FINGER_TRAVEL
from energies.terms.attractor import AttractorEnergy
from energies.terms.collision import CollisionEnergy, PlaneField
from energies.terms.demo_path import DemoPathEnergy, align
from energies.terms.orientation import ApproachOrientationEnergy

Array = np.ndarray


def _mm(a: Array, b: Array) -> Array:
    """a @ b for 2-D arrays by torch: NumPy's OpenBLAS would start threads of its own for these
    (a few hundred rows), which fight torch's spinning OpenMP threads for the cores and make a
    sub-millisecond step many times slower; the rest of this file is too small to thread."""
    return torch.mm(torch.from_numpy(a), torch.from_numpy(b)).numpy()


def _cross(a: Array, b: Array) -> Array:
    """a × b along the last axis (broadcasting), without np.cross's per-call setup."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], -1)


@dataclass(frozen=True)
class HostGradient:
    """∂L/∂(points) of one unweighted term, as NumPy arrays; None where the term does not read
    them. Sphere centres are coordinates first, (3, N, S) with N = B·H."""

    ee_pos: Array | None = None  # (B, H, 3)
    ee_rot: Array | None = None  # (B, H, 3, 3)
    centres: Array | None = None  # (3, N, S)


@dataclass(frozen=True)
class HostDecoded:
    rot: Array  # (N, F, 3, 3)
    pos: Array  # (N, F, 3)
    points: Array  # (N, 3, S) sphere centres, coordinates in the middle
    finger: Array  # (N,) opening before the clamp
    gripper: Array  # (B, H)
    batch: int
    horizon: int

    @property
    def ee_shape(self) -> tuple[int, int]:
        return self.batch, self.horizon

    @cached_property
    def flat_points(self) -> Array:
        """(3, N·S), point p = n·S + s: the centres as the collision terms read them (made once
        for all of them)."""
        return self.points.transpose(1, 0, 2).reshape(3, -1)

    @cached_property
    def flat_points_double(self) -> Array:
        """flat_points in float64, as the C loops read them."""
        return np.ascontiguousarray(self.flat_points, dtype=np.float64)


class HostKinematics:
    """TreeKinematics.evaluate and .vjp on NumPy arrays (the same plan and constants)."""

    def __init__(self, kinematics: TreeKinematics) -> None:
        plan = kinematics._plan
        host = lambda t: t.detach().cpu().numpy()  # noqa: E731
        self.frame_slot = host(plan.frame_slot)
        # (F, 4, 16): each frame's base, sin, cos and slide terms, flattened
        parts = (plan.base, plan.sin_term, plan.cos_term, plan.slide_term)
        terms = np.stack([host(t) for t in parts], 1)
        self.terms = np.ascontiguousarray(terms.reshape(terms.shape[0], 4, 16))
        self.groups = plan.groups
        self.order = None if plan.in_order else host(plan.order)
        self.point_matrix = host(kinematics._point_matrix)  # (F*4, P)
        moving = host(plan.moving_frames)
        self.moving = moving
        self.below = np.ascontiguousarray(host(kinematics._descendants)[moving])  # (J, F)
        self.axis = host(kinematics.tree.axis)[moving]  # (J, 3), in the joint's frame
        self.revolute_j = host(plan.revolute)[moving]  # (J,)
        # (F, J): 1 where frame f lies below (or is) the frame joint j drives
        self.frame_below = np.ascontiguousarray(self.below.T)
        self.point_frame = host(kinematics.point_frame)  # (P,)
        self.point_local = host(kinematics.point_local)  # (P, 3), in the point's frame
        # (P, J): the same for each point's frame
        self.points_below = np.ascontiguousarray(self.frame_below[self.point_frame])

    def evaluate(self, q: Array) -> tuple[Array, Array, Array]:
        """q (N, J) -> rotations (N, F, 3, 3), origins (N, F, 3), points (N, 3, P)."""
        value = q[:, self.frame_slot]
        n, frames_count = value.shape
        # base + sin q · sin_term + (1 − cos q) · cos_term + q · slide_term, as one matmul
        trig = np.stack([np.ones_like(value), np.sin(value), 1.0 - np.cos(value), value], -1)
        local = (trig[..., None, :] @ self.terms).reshape(n, frames_count, 4, 4)
        world: dict[int, Array] = {}
        parts: list[Array] = []
        for anchor, frames in self.groups:
            contiguous = frames == tuple(range(frames[0], frames[-1] + 1))
            block = local[:, frames[0] : frames[-1] + 1] if contiguous else local[:, list(frames)]
            if anchor >= 0:
                block = world[anchor][:, None] @ block
            parts.append(block)
            for i, f in enumerate(frames):
                world[f] = block[:, i]
        transforms = np.concatenate(parts, 1)
        if self.order is not None:
            transforms = transforms[:, self.order]
        side_by_side = transforms[:, :, :3, :].transpose(0, 2, 1, 3).reshape(n, 3, -1)
        points = _mm(side_by_side.reshape(n * 3, -1), self.point_matrix).reshape(n, 3, -1)
        return transforms[..., :3, :3], transforms[..., :3, 3], points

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
        """(T, N, J) joint gradients of T stacked gradients: on frame `frame`'s rotation
        (T, N, 3, 3) and origin (T, N, 3), and on the points (T, N, 3, P) at points (N, 3, P);
        None: zero.

        As TreeKinematics.vjp, with the points' share summed per joint directly: a point p with
        gradient g passes its frame the force g and the moment p × g (what the frame's [R | t]
        gradient turns into there), so the sums below each joint are one matmul with the
        (P, J) table of the points below it."""
        count = next(g.shape[0] for g in (grad_rot, grad_pos, grad_points) if g is not None)
        n = pos.shape[0]
        joints = self.below.shape[0]
        dtype = pos.dtype
        if grad_points is None:
            wrench = np.zeros((count, n, 6, joints), dtype=dtype)
        else:
            p0, p1, p2 = points[:, 0], points[:, 1], points[:, 2]
            g0, g1, g2 = grad_points[:, :, 0], grad_points[:, :, 1], grad_points[:, :, 2]
            moments = [p1 * g2 - p2 * g1, p2 * g0 - p0 * g2, p0 * g1 - p1 * g0]
            per_point = np.concatenate([grad_points, np.stack(moments, 2)], 2)  # (T, N, 6, P)
            flat = _mm(per_point.reshape(count * n * 6, -1), self.points_below)
            wrench = flat.reshape(count, n, 6, joints)
        force_below, moment_below = wrench[:, :, :3], wrench[:, :, 3:]  # (T, N, 3, J)
        origin = pos[:, frame]  # (N, 3)
        direct = np.zeros((count, n, 3), dtype=dtype)
        if grad_rot is not None:
            # vex of the skew part of R Gᵀ: Σ_k R[:, k] × G[:, k]
            r = rot[:, frame]
            r0, r1, r2 = r[..., 0, :], r[..., 1, :], r[..., 2, :]
            q0, q1, q2 = grad_rot[..., 0, :], grad_rot[..., 1, :], grad_rot[..., 2, :]
            twist = [(r1 * q2 - r2 * q1).sum(-1), (r2 * q0 - r0 * q2).sum(-1)]
            twist.append((r0 * q1 - r1 * q0).sum(-1))
            direct = direct + np.stack(twist, -1)
        if grad_pos is not None:
            direct = direct + _cross(origin, grad_pos)
            force_below = force_below + grad_pos[..., None] * self.frame_below[frame]
        if grad_rot is not None or grad_pos is not None:
            moment_below = moment_below + direct[..., None] * self.frame_below[frame]
        joint_rot = np.take(rot, self.moving, 1)  # (N, J, 3, 3)
        axis_world = (joint_rot * self.axis[:, None, :]).sum(-1).transpose(0, 2, 1)  # (N, 3, J)
        joint_origin = np.take(pos, self.moving, 1).transpose(0, 2, 1)  # (N, 3, J)
        o0, o1, o2 = joint_origin[:, 0], joint_origin[:, 1], joint_origin[:, 2]
        f0, f1, f2 = force_below[:, :, 0], force_below[:, :, 1], force_below[:, :, 2]
        lever = np.stack([o1 * f2 - o2 * f1, o2 * f0 - o0 * f2, o0 * f1 - o1 * f0], 2)
        about_joint = moment_below - lever
        effort = self.revolute_j * about_joint + (1.0 - self.revolute_j) * force_below
        return (axis_world * effort).sum(2)


def _select_waypoints(values: Array, waypoints: Any) -> Array:
    if waypoints == "all":
        return values.sum(-1)
    if waypoints == "last":
        return values[:, -1]
    return values[:, : int(waypoints)].sum(-1)


def _waypoint_mask(waypoints: Any, horizon: int, dtype: Any) -> Array:
    mask = np.zeros(horizon, dtype=dtype)
    if waypoints == "all":
        mask[:] = 1.0
    elif waypoints == "last":
        mask[-1] = 1.0
    else:
        mask[: int(waypoints)] = 1.0
    return mask


def _target(target: Sequence[float] | Tensor, dtype: Any) -> Array:
    """(3,) or (B, 3) -> broadcastable to (B, 1, 3), as target_tensor()."""
    if isinstance(target, Tensor):
        value = target.detach().cpu().numpy().astype(dtype, copy=False)
    else:
        value = np.asarray(target, dtype=dtype)
    if value.shape[-1] != 3 or value.ndim > 2:
        raise ValueError(f"target must be (3,) or (B, 3), got shape {tuple(value.shape)}")
    return value.reshape(-1, 1, 3)


class _HostVoxels:
    """A VoxelDistanceField's grids and constants as arrays (zero-copy views of its tensors).

    np.take rather than fancy indexing throughout: it is several times faster at these sizes."""

    def __init__(self, field: VoxelDistanceField) -> None:
        host = lambda t: t.detach().cpu().numpy()  # noqa: E731
        self._field = weakref.ref(field)  # weak: these grids are cached by their field
        self.first = host(field._first_centre)[:, None]
        self.last = host(field._last_centre)[:, None]
        self.voxel_size = field.voxel_size
        self.last_cell = host(field._last_cell)[:, None]
        _, y, z = field.shape
        self.cell_strides = ((y - 1) * (z - 1), z - 1)
        self.point_strides = (y * z, z)
        corner = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], np.intp)
        # (8, 1): corner a·4 + b·2 + c of a cell, as a flat offset in the grid of centres
        self.corner_offsets = (corner @ np.array([y * z, z, 1], np.intp))[:, None]
        self.cell_minimum = host(field.cell_minimum())
        self.values = host(field.distance_grid).reshape(-1)
        self.gradients = host(field._gradients).reshape(3, -1)
        self._native: tuple[Any, list[Array]] | None = None

    @property
    def field(self) -> VoxelDistanceField:
        field = self._field()
        assert field is not None, "a guidance that reads these grids holds their field"
        return field

    def native(self) -> tuple[Any, list[Array]]:
        """The C loops' view of these grids and the arrays it points into (fused_native.voxels),
        made once."""
        if self._native is None:
            self._native = fused_native.voxels(self)
        return self._native

    def bounded(self, points: Array) -> tuple[Array, tuple[Array, ...]]:
        """The lower bound (P,) at points (3, P) and what value_and_slope reads of them."""
        inside = np.minimum(np.maximum(points, self.first), self.last)
        offset = points - inside
        length = np.sqrt((offset * offset).sum(0) + 1e-12)
        position = (inside - self.first) / self.voxel_size
        cell = np.fmin(np.fmax(np.floor(position), 0.0), self.last_cell)  # NaN: cell 0
        index = cell.astype(np.intp)
        flat = index[0] * self.cell_strides[0] + index[1] * self.cell_strides[1] + index[2]
        bound = np.take(self.cell_minimum, flat) + (length - 1e-6)
        # rows 0-2 offset, 3 length, 4-6 position, 7-9 cell: a subset is one take
        packed = np.concatenate([offset, length[None], position, cell])
        return bound, (packed, flat)

    def value_and_slope(
        self, query: tuple[Array, ...], active: Array, slope: bool
    ) -> tuple[Array, Array | None]:
        packed, flat = query
        chosen = np.take(packed, active, 1)
        offset, length, position, cell = chosen[:3], chosen[3], chosen[4:7], chosen[7:]
        fraction = position - cell
        pairs = np.stack([1.0 - fraction, fraction])  # (2, 3, A): low and high corner weights
        weights = (
            pairs[:, None, None, 0] * pairs[None, :, None, 1] * pairs[None, None, :, 2]
        ).reshape(8, -1)
        table = self.field.fused_query_table()  # counts the query as the torch path does
        if table is not None:  # one row of 32 per point: 8 distances, then 3 x 8 gradients
            rows = torch.from_numpy(np.take(table.numpy(), np.take(flat, active), 0))
            # torch's bmm: NumPy's batched matmul and einsum are ~3x slower at this shape
            mixed = torch.bmm(rows.view(-1, 4, 8), torch.from_numpy(weights.T)[:, :, None])
            interpolated = mixed.numpy()[..., 0].T  # (4, A): distance, gradient
            value, gradient = interpolated[0], interpolated[1:]
        else:
            index = cell.astype(np.intp)
            stride = self.point_strides
            lowest = index[0] * stride[0] + index[1] * stride[1] + index[2]
            corners = lowest + self.corner_offsets  # (8, A)
            value = (np.take(self.values, corners) * weights).sum(0)
            gradient = None
            if slope:
                gradient = (np.take(self.gradients, corners, 1) * weights).sum(1)  # (3, A)
        value = value + (length - 1e-6)
        if not slope or gradient is None:
            return value, None
        return value, gradient * (offset == 0.0) + offset / length


def _analytic(field: SphereRepeller | PlaneField, points: Array) -> tuple[Array, Array]:
    if isinstance(field, PlaneField):
        slope = np.zeros_like(points)
        slope[2] = 1.0
        return points[2] - field.height, slope
    centre = np.asarray(field.centre, dtype=points.dtype)
    offset = points - centre[:, None]
    length = np.sqrt((offset * offset).sum(0) + 1e-12)
    return length - field.radius, offset / length


class _HostCollision:
    def __init__(
        self,
        energy: CollisionEnergy,
        parts: list[Any],
        dtype: Any,
        radii: Array,
        margin: float,
        native: bool,
    ) -> None:
        self.floor = energy.floor
        self.voxels = [_host_voxels(f) for f in parts if isinstance(f, VoxelDistanceField)]
        self.analytic = [f for f in parts if not isinstance(f, VoxelDistanceField)]
        barrier = energy.barrier
        barrier = barrier.detach().cpu().numpy() if isinstance(barrier, Tensor) else barrier
        self.barrier = np.broadcast_to(np.asarray(barrier, dtype=dtype), radii.shape)
        weights = energy.weights
        self.weights = None if weights is None else weights.detach().cpu().numpy().astype(dtype)
        self.radii = radii
        self.reach = self.barrier + radii + margin  # beyond it a sphere is inactive
        # a union of more fields than the C loops hold (many user repellers) keeps NumPy's
        fits = len(parts) <= fused_native.MAX_FIELDS
        self.native = _NativeCollision(self) if native and fits else None

    def __call__(
        self, decoded: HostDecoded, grad: bool, ee_pos: Array, ee_rot: Array
    ) -> tuple[Array, HostGradient]:
        n, _, spheres = decoded.points.shape
        if self.native is not None:
            energy, slope = self.native(decoded, spheres, grad)
            if slope is None:
                return energy, HostGradient()
            return energy, HostGradient(centres=slope.reshape(3, n, spheres))
        points = decoded.flat_points  # (3, P), p = n·S + s
        dtype = points.dtype
        queries = [(v, *v.bounded(points)) for v in self.voxels]
        analytic = [_analytic(f, points) for f in self.analytic]
        bounds = [b for _, b, _ in queries] + [v for v, _ in analytic]
        if not bounds:
            bound = np.full(points.shape[1], NO_OBSTACLE_DISTANCE, dtype=dtype)
        else:
            bound = bounds[0] if len(bounds) == 1 else np.stack(bounds).min(0)
        active = np.flatnonzero((bound.reshape(n, spheres) <= self.reach).reshape(-1))
        per_point = np.zeros(points.shape[1], dtype=dtype)
        slope_out = np.zeros_like(points) if grad else None
        if active.size > 0:
            values: list[Array] = []
            slopes: list[Array] = []
            for voxels, _, query in queries:
                v, s = voxels.value_and_slope(query, active, grad)
                values.append(v)
                if s is not None:
                    slopes.append(s)
            for v, s in analytic:
                values.append(np.take(v, active))
                slopes.append(np.take(s, active, 1))
            sphere = active % spheres
            clearance = values[0] if len(values) == 1 else np.stack(values).min(0)
            clearance = clearance - np.take(self.radii, sphere)
            d = np.take(self.barrier, sphere)
            floor = self.floor
            ratio = clearance / d
            log_part = -np.log(np.clip(ratio, floor, 1.0))
            linear = np.maximum(floor - ratio, 0.0) / floor
            point = log_part + linear
            w = None if self.weights is None else np.take(self.weights, sphere)
            if w is not None:
                point = point * w
            per_point[active] = point
            if slope_out is not None:
                inner = (ratio >= floor) & (ratio <= 1.0)
                with np.errstate(divide="ignore"):
                    steep = -1.0 / ratio
                below = (ratio < floor).astype(dtype) * (-1.0 / floor)
                d_ratio = np.where(inner, steep, below)
                d_clear = d_ratio / d if w is None else d_ratio * w / d
                if len(values) == 1:
                    slope = slopes[0]
                else:
                    stacked = np.stack(values)
                    tie = (stacked == stacked.min(0)).astype(dtype)
                    slope = (tie[:, None] * np.stack(slopes)).sum(0) / tie.sum(0)
                slope_out[:, active] = d_clear * slope
        energy = per_point.reshape(decoded.batch, -1).sum(-1)
        if slope_out is None:
            return energy, HostGradient()
        return energy, HostGradient(centres=slope_out.reshape(3, n, spheres))


class _NativeCollision:
    """_HostCollision.__call__'s loops in C (energies/fused_native.py), from its tables."""

    def __init__(self, host: _HostCollision) -> None:
        double = lambda a: np.ascontiguousarray(a, dtype=np.float64)  # noqa: E731
        views = [v.native() for v in host.voxels]
        self.keep = [arrays for _, arrays in views]  # the grids the C views point into
        spheres = [f for f in host.analytic if isinstance(f, SphereRepeller)]
        self.fields = fused_native.CollisionFields(
            [view for view, _ in views],
            double([[*f.centre, f.radius] for f in spheres]),
            double([f.height for f in host.analytic if isinstance(f, PlaneField)]),
        )
        self.dtype = host.radii.dtype
        self.constants = fused_native.CollisionConstants(
            host.radii, host.barrier, host.weights, host.reach, host.floor, NO_OBSTACLE_DISTANCE
        )

    def __call__(
        self, decoded: HostDecoded, spheres: int, grad: bool
    ) -> tuple[Array, Array | None]:
        points = decoded.flat_points_double
        per_batch = points.shape[1] // decoded.batch
        return fused_native.collision(
            points, spheres, per_batch, decoded.batch, self.fields, self.constants, grad,
            self.dtype,
        )  # fmt: skip


class _HostAttractor:
    def __init__(self, energy: AttractorEnergy) -> None:
        self.energy = energy

    def __call__(
        self, decoded: HostDecoded, grad: bool, ee_pos: Array, ee_rot: Array
    ) -> tuple[Array, Any]:
        e = self.energy
        offset = ee_pos - _target(e.target, ee_pos.dtype)
        per_waypoint = (offset * offset).sum(-1) / (2.0 * e.sigma**2)
        energy = _select_waypoints(per_waypoint, e.waypoints)
        if not grad:
            return energy, HostGradient()
        mask = _waypoint_mask(e.waypoints, decoded.horizon, ee_pos.dtype)
        return energy, HostGradient(ee_pos=offset * (mask[:, None] / e.sigma**2))


class _HostDemoPath:
    def __init__(self, energy: DemoPathEnergy, dtype: Any) -> None:
        self.energy = energy
        self.path = energy.path.detach().cpu().numpy().astype(dtype)  # as the energy reads it

    def __call__(
        self, decoded: HostDecoded, grad: bool, ee_pos: Array, ee_rot: Array
    ) -> tuple[Array, Any]:
        e = self.energy
        index, matched = align(ee_pos, self.path, e.progress, e.window, e.alignment)
        offset = ee_pos - self.path[index]
        mask = matched.astype(ee_pos.dtype)
        energy = ((offset * offset).sum(-1) * mask).sum(-1) / (2.0 * e.sigma**2)
        if not grad:
            return energy, HostGradient()
        return energy, HostGradient(ee_pos=offset * (mask[..., None] / e.sigma**2))


class _HostOrientation:
    def __init__(self, energy: ApproachOrientationEnergy) -> None:
        self.energy = energy

    def __call__(
        self, decoded: HostDecoded, grad: bool, ee_pos: Array, ee_rot: Array
    ) -> tuple[Array, Any]:
        e = self.energy
        to_target = _target(e.target, ee_pos.dtype) - ee_pos
        length = np.sqrt((to_target * to_target).sum(-1, keepdims=True) + e.softening**2)
        wanted = to_target / length
        g = np.asarray(e.approach_axis, dtype=ee_pos.dtype)
        approach = ee_rot @ g
        along = (approach * wanted).sum(-1)
        energy = _select_waypoints(1.0 - along, e.waypoints)
        if not grad:
            return energy, HostGradient()
        mask = _waypoint_mask(e.waypoints, decoded.horizon, ee_pos.dtype)[:, None]
        d_pos = (approach - along[..., None] * wanted) / length
        d_rot = -wanted[..., :, None] * g
        return energy, HostGradient(ee_pos=d_pos * mask, ee_rot=d_rot * mask[..., None])


# A robot's tables and a field's grids as arrays, made once per object (a re-plan fuses anew;
# the robot and, in a still scene, the field are the same objects): both are read, never written.
_KINEMATICS: weakref.WeakKeyDictionary[TreeKinematics, dict[bool, tuple[Any, bool]]] = (
    weakref.WeakKeyDictionary()
)
_VOXELS: weakref.WeakKeyDictionary[VoxelDistanceField, _HostVoxels] = weakref.WeakKeyDictionary()


def _host_kinematics(kinematics: TreeKinematics, native: bool) -> tuple[Any, bool]:
    """The host kinematics of a TreeKinematics (in C where asked and supported), and whether
    it runs in C (then collision's loops do too: their tables need no check)."""
    made = _KINEMATICS.setdefault(kinematics, {})
    if native not in made:
        host = HostKinematics(kinematics)
        in_c = native and fused_native.NativeKinematics.supports(host)
        made[native] = (fused_native.NativeKinematics(host) if in_c else host, in_c)
    return made[native]


def _host_voxels(field: VoxelDistanceField) -> _HostVoxels:
    if field not in _VOXELS:
        _VOXELS[field] = _HostVoxels(field)
    return _VOXELS[field]


def _weighted(chosen: list[tuple[float, HostGradient]], name: str) -> Array | None:
    """Σ weight · gradient.name over the (weight, gradient) pairs that have one (None: none)."""
    total: Array | None = None
    for weight, part in chosen:
        g = getattr(part, name)
        if g is None:
            continue
        total = weight * g if total is None else total + weight * g
    return total


@dataclass(frozen=True)
class HostContext:
    """What a term's host handler is made with: the robot's dtype and sphere radii (S,),
    fused.py's BOUND_MARGIN, and whether the loops run in C."""

    dtype: Any
    radii: Array
    margin: float
    native: bool


# A term's host handler: made by its Accelerated.numpy (energies.terms.registry) from the energy,
# its torch handler (fused.py) and a HostContext; called (decoded, grad, ee_pos (B, H, 3),
# ee_rot (B, H, 3, 3)) -> ((B,) energy, HostGradient).
def host_collision(energy: CollisionEnergy, fused: Any, context: HostContext) -> _HostCollision:
    c = context
    return _HostCollision(energy, fused.parts, c.dtype, c.radii, c.margin, c.native)


def host_attractor(energy: AttractorEnergy, fused: Any, context: HostContext) -> _HostAttractor:
    return _HostAttractor(energy)


def host_demo_path(energy: DemoPathEnergy, fused: Any, context: HostContext) -> _HostDemoPath:
    return _HostDemoPath(energy, context.dtype)


def host_orientation(
    energy: ApproachOrientationEnergy, fused: Any, context: HostContext
) -> _HostOrientation:
    return _HostOrientation(energy)


class HostStep:
    """The fused step on the CPU in NumPy; FusedGuidance calls it (see the module docstring)."""

    def __init__(
        self,
        decoder: JointPositionDecoder,
        guidance: Guidance,
        handlers: list[tuple[Callable[..., Any], Any]],
        margin: float,
        native: bool | None = None,
    ) -> None:
        """handlers: each term's (host handler factory, torch handler), see HostContext;
        margin: fused.py's BOUND_MARGIN; native: the loops in C (None: when they are built; True
        without them raises)."""
        robot = decoder.robot
        if native and not fused_native.available():
            raise RuntimeError("the fused step's C loops are not built (energies/fused_kernel.c)")
        if native is None:
            native = fused_native.available()
        self.kinematics, self.native = _host_kinematics(robot.kinematics, native)
        self.ee = robot.ee_index
        self.radii = robot.sphere_radii.detach().numpy()
        self.dtype = self.radii.dtype
        unnormalize = decoder.unnormalize
        self.mode = None if unnormalize is None else unnormalize.mode
        self.low = self.high = self.scale = None
        if unnormalize is not None:
            self.low = np.asarray(unnormalize.low, dtype=self.dtype)
            self.high = np.asarray(unnormalize.high, dtype=self.dtype)
            self.scale = (
                self.high if unnormalize.mode == "mean_std" else 0.5 * (self.high - self.low)
            )
        context = HostContext(self.dtype, self.radii, margin, native)
        self.handlers: list[Any] = [
            make(term.energy, fused, context)
            for term, (make, fused) in zip(guidance.terms, handlers, strict=True)
        ]

    def decode(self, actions: Tensor) -> HostDecoded:
        a = actions.detach().numpy()
        if self.low is not None and self.high is not None:
            if self.mode == "mean_std":
                a = a * self.high + self.low
            else:
                a = (a + 1.0) * 0.5 * (self.high - self.low) + self.low
        batch, horizon = a.shape[:2]
        finger = a[..., 7].reshape(-1)
        held = np.clip(finger, *FINGER_TRAVEL)[:, None]
        q = np.concatenate([a[..., :7].reshape(-1, 7), held, held], -1)
        rot, pos, points = self.kinematics.evaluate(q)
        return HostDecoded(rot, pos, points, finger, a[..., 7], batch, horizon)

    def evaluate(
        self, decoded: HostDecoded, grad: bool
    ) -> tuple[Array, Array, list[Array], list[HostGradient]]:
        """ee position (B, H, 3), rotation (B, H, 3, 3), each term's energy and gradient."""
        b, h = decoded.ee_shape
        ee_pos = decoded.pos[:, self.ee].reshape(b, h, 3)
        ee_rot = decoded.rot[:, self.ee].reshape(b, h, 3, 3)
        energies: list[Array] = []
        gradients: list[HostGradient] = []
        for handler in self.handlers:
            e, g = handler(decoded, grad, ee_pos, ee_rot)
            energies.append(e)
            gradients.append(g)
        return ee_pos, ee_rot, energies, gradients

    def action_gradients(
        self, decoded: HostDecoded, gradients: list[HostGradient], combinations: list[list[float]]
    ) -> Array:
        """(T, B, H, D): the action gradient of each weighted sum of the terms (weights per
        handler), all in one vector-Jacobian product."""
        n = decoded.pos.shape[0]
        count = len(combinations)
        spheres = self.radii.shape[0]
        # Each weighted sum in the terms' dtype, as before; written straight into the layout
        # the vjp reads (float64 for the C loops, which would convert it anyway).
        layout = np.float64 if self.native else self.dtype
        shapes = {"ee_pos": (n, 3), "ee_rot": (n, 3, 3), "centres": (n, 3, spheres)}
        stacked: dict[str, Array | None] = dict.fromkeys(shapes)
        for t, weights in enumerate(combinations):
            chosen = [(w, g) for w, g in zip(weights, gradients, strict=True) if w != 0.0]
            for name, shape in shapes.items():
                total = _weighted(chosen, name)
                if total is None:
                    continue
                buffer = stacked[name]
                if buffer is None:
                    buffer = stacked[name] = np.zeros((count, *shape), dtype=layout)
                if name == "centres":  # (3, N, S) -> (N, 3, S)
                    total = total.transpose(1, 0, 2)
                buffer[t] = total.reshape(shape)
        grad_pos, grad_rot, grad_points = stacked["ee_pos"], stacked["ee_rot"], stacked["centres"]
        if grad_pos is None and grad_rot is None and grad_points is None:
            joints = np.zeros((count, n, self.kinematics.axis.shape[0]), dtype=self.dtype)
        else:
            joints = self.kinematics.vjp(
                decoded.rot, decoded.pos, decoded.points, self.ee, grad_rot, grad_pos, grad_points
            )
        low, high = FINGER_TRAVEL
        travel = ((decoded.finger >= low) & (decoded.finger <= high)).astype(self.dtype)
        finger = (joints[..., 7] + joints[..., 8]) * travel
        grad = np.concatenate([joints[..., :7], finger[..., None]], -1)
        grad = grad.reshape(count, decoded.batch, decoded.horizon, 8)
        return grad if self.scale is None else grad * self.scale
