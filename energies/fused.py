"""The fused guidance step: decode, kinematics, energies and their gradient in closed form.

The reference path builds an autograd graph per step (decoder, kinematics node, field node, each
term's arithmetic) and walks it back: on a CPU with 128 configurations that is a few hundred small
operations, nearly all of it per-operation overhead. Here the same numbers come from one forward
pass without a graph and explicit derivatives:

    a = unnormalize(x)                 ∂a/∂x = the Unnormalizer's scale
    q → frames, sphere centres         TreeKinematics.evaluate, then TreeKinematics.vjp
    collision  L = Σ w_s L_C(s/d)      ∂L/∂c = w_s L_C'(s/d)/d · ∇SDF(c)
    attractor  ‖x − x*‖²/(2σ²)         ∂L/∂x = (x − x*)/σ²
    orientation 1 − (R g)·r*           ∂L/∂R = −r* gᵀ, ∂L/∂x from r* = (x* − x)/‖x* − x‖
    demo path  Σ_matched ‖x − h_k‖²/(2σ²)  ∂L/∂x = (x − h_k)/σ² where matched (the alignment
                                       is a discrete choice, without gradient, as in the reference)

Collision spheres far from every obstacle cost nothing: a lower bound of the distance (each voxel
cell's least corner value) finds the spheres that may lie inside their barrier, and only those are
interpolated. Beyond the barrier the energy and its gradient are exactly zero, as in the reference.

fuse() says whether a decoder and guidance are covered (a joint-position decoder on the Panda;
every term's energy with a fast path registered in energies.terms.registry: here collision on
voxel fields with the smooth gradient, sphere repellers, planes and their unions; attractor;
orientation; demo path; all in the robot's dtype). Anything else (relative end-effector
decoders, gradient="exact", a term kind without a fast path) is None there and the sampler keeps
its autograd path, which stays the reference the tests compare against
(tests/energies/test_fused.py).

On the CPU the same numbers are computed in NumPy (energies/fused_numpy.py), where an operation
costs a few µs instead of torch's ~20, with the kinematics and collision loops in C when they are
built (energies/fused_native.py; then at any batch size, else up to HOST_MAX_CONFIGURATIONS); the
torch code below is the path for other devices and larger batches, and the reference that
tests/energies/test_fused_numpy.py holds the NumPy path to.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from energies.decoders import JointPositionDecoder, Unnormalizer
from energies.field import NO_OBSTACLE_DISTANCE, SphereRepeller, UnionField, VoxelDistanceField
from energies.fused_numpy import (
    HostDecoded,
    HostGradient,
    HostStep,
    host_attractor,
    host_collision,
    host_demo_path,
    host_orientation,
)
from energies.guidance import Guidance, GuidanceValue
from energies.robot import FINGER_TRAVEL, Panda
from energies.terms import registry
from energies.terms.attractor import AttractorEnergy, select_waypoints, target_tensor
from energies.terms.collision import CollisionEnergy, PlaneField
from energies.terms.demo_path import DemoPathEnergy
from energies.terms.orientation import ApproachOrientationEnergy
from energies.terms.registry import Accelerated
from energies.trajectory import RobotTrajectory

# Spheres whose distance bound lies within this much of their barrier are evaluated exactly; it
# covers rounding in the bound (float32 interpolation weights), not geometry.
BOUND_MARGIN = 1e-4  # metres
# Up to this many configurations (B·H) a CPU step runs in NumPy (energies/fused_numpy.py), whose
# operations cost 1-3 µs where torch's cost ~20; beyond it torch's two-thread kernels win (at
# 512 the two take the same time, at 2048, initial-noise selection's size, NumPy 1.5x longer).
# With its loops in C (energies/fused_native.py) the host path is faster than torch's kernels at
# every batch size the sampler uses (`omniguide bench guidance`), and takes them all.
HOST_MAX_CONFIGURATIONS = 384


@dataclass(frozen=True)
class _Decoded:
    trajectory: RobotTrajectory
    rot: Tensor  # (N, F, 3, 3) every frame, N = B·H
    pos: Tensor  # (N, F, 3)
    finger: Tensor  # (N,) opening before the clamp to the finger travel


@dataclass(frozen=True)
class TermGradient:
    """∂L/∂(points) of one unweighted term; None where the term does not read them."""

    ee_pos: Tensor | None = None  # (B, H, 3)
    ee_rot: Tensor | None = None  # (B, H, 3, 3)
    sphere_centres: Tensor | None = None  # (B, H, S, 3)


@dataclass(frozen=True)
class FusedValue:
    trajectory: RobotTrajectory
    value: GuidanceValue
    cartesian: dict[str, TermGradient]  # name -> ∂L_i/∂points, unweighted


# ------------------------------------------------------------------------------------ fields
def _field_parts(field: Any) -> list[Any] | None:
    """The fields a union is the minimum of, if every one is covered."""
    if isinstance(field, UnionField):
        parts: list[Any] = []
        for f in field.fields:
            inner = _field_parts(f)
            if inner is None:
                return None
            parts.extend(inner)
        return parts
    if type(field) is VoxelDistanceField and field.gradient == "smooth":
        return [field]
    if type(field) in (SphereRepeller, PlaneField):
        return [field]
    return None


def _analytic(field: SphereRepeller | PlaneField, points: Tensor) -> tuple[Tensor, Tensor]:
    """Distance (P,) and its gradient (3, P) of a plane or a sphere repeller at points (3, P)."""
    if isinstance(field, PlaneField):
        slope = torch.zeros_like(points)
        slope[2] = 1.0
        return points[2] - field.height, slope
    centre = torch.as_tensor(field.centre, dtype=points.dtype, device=points.device)
    offset = points - centre[:, None]
    length = torch.sqrt((offset * offset).sum(0) + 1e-12)
    return length - field.radius, offset / length


class _Collision:
    """CollisionEnergy on a covered field; evaluates only spheres that may be inside the barrier."""

    def __init__(self, energy: CollisionEnergy, parts: list[Any], like: Tensor) -> None:
        self.energy = energy
        self.parts = parts
        barrier = torch.as_tensor(energy.barrier, dtype=like.dtype, device=like.device)
        self.barrier = barrier
        self.weights = None if energy.weights is None else energy.weights.to(like)

    def __call__(self, trajectory: RobotTrajectory, grad: bool) -> tuple[Tensor, TermGradient]:
        centres = trajectory.sphere_centres
        batch, horizon, spheres = centres.shape[:3]
        # Coordinates first, (3, P), point p = (b·H + h)·S + s: every operation runs along P.
        points = centres.permute(3, 0, 1, 2).reshape(3, -1)
        radii = trajectory.sphere_radii
        barrier = self.barrier.expand(spheres) if self.barrier.ndim == 0 else self.barrier
        # The reach of each point: a sphere farther than this from every obstacle is inactive.
        reach = (barrier + radii + BOUND_MARGIN).repeat(batch * horizon)
        voxels = [(f, f.bounded(points)) for f in self.parts if isinstance(f, VoxelDistanceField)]
        analytic = [
            _analytic(f, points) for f in self.parts if not isinstance(f, VoxelDistanceField)
        ]
        bounds = [q.bound for _, q in voxels] + [v for v, _ in analytic]
        if not bounds:  # no field: NO_OBSTACLE_DISTANCE everywhere, a constant
            bound = torch.full_like(points[0], NO_OBSTACLE_DISTANCE)
        else:
            bound = bounds[0] if len(bounds) == 1 else torch.stack(bounds).amin(0)
        active = torch.nonzero(bound <= reach).squeeze(1)
        per_point = torch.zeros_like(points[0])
        slope_out = torch.zeros_like(points) if grad else None
        if active.numel() > 0:
            values: list[Tensor] = []
            slopes: list[Tensor] = []
            for f, query in voxels:
                v, s = f.value_and_slope(query.select(active), grad)
                values.append(v)
                if s is not None:
                    slopes.append(s)
            for v, s in analytic:
                values.append(v.index_select(0, active))
                slopes.append(s.index_select(1, active))
            # each active point's sphere radius, barrier and weight, in one gather
            per_sphere = [radii, barrier] + ([] if self.weights is None else [self.weights])
            sphere = torch.stack(per_sphere).index_select(1, active % spheres)
            clearance = values[0] if len(values) == 1 else torch.stack(values).amin(0)
            clearance = clearance - sphere[0]
            d = sphere[1]
            floor = self.energy.floor
            ratio = clearance / d
            log_part = -torch.log(ratio.clamp(min=floor, max=1.0))
            linear = torch.relu(floor - ratio) / floor
            point = log_part + linear
            w = None if self.weights is None else sphere[2]
            if w is not None:
                point = point * w
            per_point.index_copy_(0, active, point)
            if slope_out is not None:
                # L_C'(r): −1/r on [floor, 1] (the clamp passes its ends), −1/floor below.
                inner = (ratio >= floor) & (ratio <= 1.0)
                d_ratio = torch.where(inner, -1.0 / ratio, (ratio < floor) * (-1.0 / floor))
                d_clear = d_ratio / d if w is None else d_ratio * w / d
                if len(values) == 1:
                    slope = slopes[0]
                else:  # the minimum's gradient, shared evenly between ties as amin's is
                    stacked = torch.stack(values)
                    tie = (stacked == stacked.amin(0)).to(points.dtype)
                    slope = (tie[:, None] * torch.stack(slopes)).sum(0) / tie.sum(0)
                slope_out.index_copy_(1, active, d_clear * slope)
        energy = per_point.view(batch, horizon * spheres).sum(-1)
        if slope_out is None:
            return energy, TermGradient()
        # (B, H, S, 3) as a view of the (3, P) layout
        gradient = slope_out.view(3, batch, horizon, spheres).permute(1, 2, 3, 0)
        return energy, TermGradient(sphere_centres=gradient)


def _waypoint_mask(waypoints: Any, horizon: int, like: Tensor) -> Tensor:
    """(H,) 1 on the waypoints select_waypoints reads, 0 elsewhere."""
    mask = torch.zeros(horizon, dtype=like.dtype, device=like.device)
    if waypoints == "all":
        mask[:] = 1.0
    elif waypoints == "last":
        mask[-1] = 1.0
    else:
        mask[: int(waypoints)] = 1.0
    return mask


class _Attractor:
    def __init__(self, energy: AttractorEnergy) -> None:
        self.energy = energy

    def __call__(self, trajectory: RobotTrajectory, grad: bool) -> tuple[Tensor, TermGradient]:
        e = self.energy
        offset = trajectory.ee_pos - target_tensor(e.target, trajectory.ee_pos)
        per_waypoint = (offset * offset).sum(-1) / (2.0 * e.sigma**2)
        energy = select_waypoints(per_waypoint, e.waypoints)
        if not grad:
            return energy, TermGradient()
        mask = _waypoint_mask(e.waypoints, trajectory.horizon, offset)
        return energy, TermGradient(ee_pos=offset * (mask[:, None] / e.sigma**2))


class _Orientation:
    def __init__(self, energy: ApproachOrientationEnergy) -> None:
        self.energy = energy

    def __call__(self, trajectory: RobotTrajectory, grad: bool) -> tuple[Tensor, TermGradient]:
        e = self.energy
        ee = trajectory.ee_pos
        to_target = target_tensor(e.target, ee) - ee
        length = torch.sqrt((to_target * to_target).sum(-1, keepdim=True) + e.softening**2)
        wanted = to_target / length
        g = torch.as_tensor(e.approach_axis, dtype=ee.dtype, device=ee.device)
        approach = trajectory.ee_rot @ g
        along = (approach * wanted).sum(-1)
        energy = select_waypoints(1.0 - along, e.waypoints)
        if not grad:
            return energy, TermGradient()
        mask = _waypoint_mask(e.waypoints, trajectory.horizon, ee)[:, None]
        # ∂(a·r*)/∂t = (a − (a·r*) r*)/ℓ with t = x* − x, ℓ = ‖t‖ softened; ∂L/∂x is +that.
        d_pos = (approach - along[..., None] * wanted) / length
        d_rot = -wanted[..., :, None] * g  # ∂L/∂R_ij = −r*_i g_j
        return energy, TermGradient(ee_pos=d_pos * mask, ee_rot=d_rot * mask[..., None])


class _DemoPath:
    def __init__(self, energy: DemoPathEnergy) -> None:
        self.energy = energy

    def __call__(self, trajectory: RobotTrajectory, grad: bool) -> tuple[Tensor, TermGradient]:
        e = self.energy
        offset, mask = e.matched_offsets(trajectory.ee_pos)
        energy = e.energy_of(offset, mask)
        if not grad:
            return energy, TermGradient()
        return energy, TermGradient(ee_pos=offset * (mask[..., None] / e.sigma**2))


# ------------------------------------------------------------------------------------ the step
class FusedGuidance:
    """A covered (decoder, guidance) pair; see the module docstring. Build it with fuse()."""

    def __init__(
        self,
        decoder: JointPositionDecoder,
        guidance: Guidance,
        handlers: list[Callable[[RobotTrajectory, bool], tuple[Tensor, TermGradient]]],
        host: HostStep | None = None,
    ) -> None:
        self.decoder = decoder
        self.guidance = guidance
        self.robot: Panda = decoder.robot
        self.handlers = handlers
        self.host = host  # the NumPy path (energies/fused_numpy.py), for CPU tensors
        unnormalize = decoder.unnormalize
        like = {"dtype": self.robot.dtype, "device": self.robot.device}
        self.low = self.high = self.scale = None
        if unnormalize is not None:
            self.low = torch.as_tensor(unnormalize.low, **like)
            self.high = torch.as_tensor(unnormalize.high, **like)
            # ∂a/∂x per action dim
            self.scale = (
                self.high if unnormalize.mode == "mean_std" else 0.5 * (self.high - self.low)
            )
        self.radii = self.robot.sphere_radii

    def _decode(self, actions: Tensor) -> _Decoded:
        unnormalize = self.decoder.unnormalize
        if unnormalize is not None:
            assert self.low is not None and self.high is not None
            if unnormalize.mode == "mean_std":
                actions = actions * self.high + self.low
            else:
                actions = (actions + 1.0) * 0.5 * (self.high - self.low) + self.low
        batch, horizon = actions.shape[:2]
        q = actions[..., :7].reshape(-1, 7)
        finger = actions[..., 7].reshape(-1, 1)
        held = finger.clamp(*FINGER_TRAVEL)
        rot, pos, points = self.robot.kinematics.evaluate(torch.cat([q, held, held], -1))
        ee = self.robot.ee_index
        trajectory = RobotTrajectory(
            ee_pos=pos[:, ee].reshape(batch, horizon, 3),
            ee_rot=rot[:, ee].reshape(batch, horizon, 3, 3),
            sphere_centres=points.reshape(batch, horizon, -1, 3),
            sphere_radii=self.radii,
            gripper=actions[..., 7],
        )
        return _Decoded(trajectory, rot, pos, finger[:, 0])

    def _evaluate(self, decoded: _Decoded, grad: bool) -> FusedValue:
        trajectory = decoded.trajectory
        energies: dict[str, Tensor] = {}
        cartesian: dict[str, TermGradient] = {}
        for term, handler in zip(self.guidance.terms, self.handlers, strict=True):
            energies[term.name], cartesian[term.name] = handler(trajectory, grad)
        total = torch.zeros(
            trajectory.batch, dtype=trajectory.ee_pos.dtype, device=trajectory.ee_pos.device
        )
        for t in self.guidance.terms:  # as Guidance.__call__ sums them
            if t.weight != 0.0:
                total = total + t.weight * energies[t.name]
        return FusedValue(trajectory, GuidanceValue(total, energies), cartesian)

    def _host_evaluate(
        self, actions: Tensor, grad: bool
    ) -> tuple[HostDecoded, list[HostGradient], FusedValue]:
        """_evaluate on the NumPy path: the same FusedValue, its tensors views of the arrays."""
        host = self.host
        assert host is not None
        decoded = host.decode(actions)
        evaluated = host.evaluate(decoded, grad)
        return decoded, evaluated[3], self._host_value(decoded, *evaluated)

    def _host_value(
        self,
        decoded: HostDecoded,
        ee_pos: np.ndarray,
        ee_rot: np.ndarray,
        energies: list[np.ndarray],
        gradients: list[HostGradient],
    ) -> FusedValue:
        host = self.host
        assert host is not None
        b, h = decoded.ee_shape
        view = torch.from_numpy
        trajectory = RobotTrajectory(
            ee_pos=view(ee_pos),
            ee_rot=view(ee_rot),
            sphere_centres=view(decoded.points.transpose(0, 2, 1).reshape(b, h, -1, 3)),
            sphere_radii=self.radii,
            gripper=view(decoded.gripper),
        )
        terms: dict[str, Tensor] = {}
        cartesian: dict[str, TermGradient] = {}
        total = np.zeros(b, dtype=host.dtype)
        for term, energy, g in zip(self.guidance.terms, energies, gradients, strict=True):
            terms[term.name] = view(energy)
            centres = None
            if g.centres is not None:
                centres = view(g.centres.transpose(1, 2, 0).reshape(b, h, -1, 3))
            cartesian[term.name] = TermGradient(
                None if g.ee_pos is None else view(g.ee_pos),
                None if g.ee_rot is None else view(g.ee_rot),
                centres,
            )
            if term.weight != 0.0:  # as Guidance.__call__ sums them
                total = total + term.weight * energy
        value = GuidanceValue(view(total), terms)
        return FusedValue(trajectory, value, cartesian)

    def _on_host(self, actions: Tensor) -> bool:
        if self.host is None or actions.device.type != "cpu":
            return False
        small = actions.shape[0] * actions.shape[1] <= HOST_MAX_CONFIGURATIONS
        return small or self.host.native

    def value(self, actions: Tensor) -> GuidanceValue:
        """guidance(decoder(actions)) without a gradient."""
        if self._on_host(actions):
            return self._host_evaluate(actions, grad=False)[2].value
        return self._evaluate(self._decode(actions), grad=False).value

    def gradient(self, actions: Tensor, weights: dict[str, float]) -> tuple[FusedValue, Tensor]:
        """The value at actions (B, H, D) and ∇_actions Σ weights[name] L_name (B, H, D)."""
        if self._on_host(actions):
            assert self.host is not None
            decoded, parts, fused = self._host_evaluate(actions, grad=True)
            per_term = [[weights.get(t.name, 0.0) for t in self.guidance.terms]]
            grad = self.host.action_gradients(decoded, parts, per_term)[0]
            return fused, torch.from_numpy(grad)
        decoded = self._decode(actions)
        fused = self._evaluate(decoded, grad=True)
        return fused, self._action_gradients(decoded, fused, [weights])[0]

    def term_gradients(self, actions: Tensor, names: list[str]) -> tuple[FusedValue, list[Tensor]]:
        """The value and each named term's own ∇_actions L_i (unweighted), from one pass back
        through the kinematics for all of them."""
        on_host = self.host_term_gradients(actions, names)
        if on_host is not None:
            fused, stacked = on_host
            assert fused is not None
            return fused, [torch.from_numpy(g) for g in stacked]
        decoded = self._decode(actions)
        fused = self._evaluate(decoded, grad=True)
        if not names:
            return fused, []
        grads = self._action_gradients(decoded, fused, [{name: 1.0} for name in names])
        return fused, list(grads.unbind(0))

    def host_term_gradients(
        self, actions: Tensor, names: list[str], value: bool = True
    ) -> tuple[FusedValue | None, np.ndarray] | None:
        """term_gradients' results with the gradients stacked (T, B, H, D) as one NumPy array
        (and the value only if asked: a step without a trace reads none of it), when the step
        runs on the NumPy path; else None."""
        if not self._on_host(actions):
            return None
        host = self.host
        assert host is not None
        decoded = host.decode(actions)
        evaluated = host.evaluate(decoded, grad=True)
        fused = self._host_value(decoded, *evaluated) if value else None
        terms = self.guidance.terms
        if not names:
            b, h = decoded.ee_shape
            return fused, np.zeros((0, b, h, actions.shape[-1]), dtype=host.dtype)
        per_term = [[1.0 if t.name == name else 0.0 for t in terms] for name in names]
        return fused, host.action_gradients(decoded, evaluated[3], per_term)

    def _cartesian(
        self, fused: FusedValue, weights: dict[str, float]
    ) -> tuple[Tensor | None, Tensor | None, Tensor | None]:
        """Σ weights[name] ∂L_name/∂(ee position, ee rotation, sphere centres); None: no term."""
        ee_pos = ee_rot = centres = None
        for name, weight in weights.items():
            if weight == 0.0:
                continue
            part = fused.cartesian[name]
            if part.ee_pos is not None:
                ee_pos = weight * part.ee_pos if ee_pos is None else ee_pos + weight * part.ee_pos
            if part.ee_rot is not None:
                ee_rot = weight * part.ee_rot if ee_rot is None else ee_rot + weight * part.ee_rot
            if part.sphere_centres is not None:
                c = part.sphere_centres
                centres = weight * c if centres is None else centres + weight * c
        return ee_pos, ee_rot, centres

    def _action_gradients(
        self, decoded: _Decoded, fused: FusedValue, combinations: list[dict[str, float]]
    ) -> Tensor:
        """(T, B, H, D): the action gradient of each weighted sum of terms, all T of them in one
        vector-Jacobian product of the kinematics (its rows stacked T times)."""
        trajectory = decoded.trajectory
        batch, horizon = trajectory.ee_pos.shape[:2]
        rot, pos = decoded.rot, decoded.pos
        n = pos.shape[0]
        count = len(combinations)
        parts = [self._cartesian(fused, w) for w in combinations]
        ee = self.robot.ee_index
        grad_pos = torch.zeros(count, *pos.shape, dtype=pos.dtype, device=pos.device)
        grad_rot = None
        if any(r is not None for _, r, _ in parts):
            grad_rot = torch.zeros(count, *rot.shape, dtype=rot.dtype, device=rot.device)
        spheres = self.robot.num_spheres
        if count == 1 and parts[0][2] is not None:
            # (N, S, 3) as a view of the coordinates-first layout the vjp multiplies
            grad_points = parts[0][2].permute(0, 1, 3, 2).reshape(n, 3, -1).transpose(1, 2)
        else:
            grad_points = torch.zeros(count, n, spheres, 3, dtype=pos.dtype, device=pos.device)
        for t, (ee_pos, ee_rot, centres) in enumerate(parts):
            if ee_pos is not None:
                grad_pos[t, :, ee] = ee_pos.reshape(n, 3)
            if ee_rot is not None and grad_rot is not None:
                grad_rot[t, :, ee] = ee_rot.reshape(n, 3, 3)
            if centres is not None and count > 1:
                grad_points[t] = centres.reshape(n, spheres, 3)
        if count > 1:
            rot = rot.repeat(count, 1, 1, 1)
            pos = pos.repeat(count, 1, 1)
        joints = self.robot.kinematics.vjp(
            rot,
            pos,
            None if grad_rot is None else grad_rot.view(-1, *grad_rot.shape[2:]),
            grad_pos.view(-1, *grad_pos.shape[2:]),
            grad_points.reshape(count * n, spheres, 3),
        )
        travel = (decoded.finger >= FINGER_TRAVEL[0]) & (decoded.finger <= FINGER_TRAVEL[1])
        finger = (joints[:, 7] + joints[:, 8]) * travel.repeat(count)
        grad = torch.cat([joints[:, :7], finger[:, None]], -1).view(count, batch, horizon, 8)
        return grad if self.scale is None else grad * self.scale


def fuse(
    decoder: Any,
    guidance: Guidance | None,
    dtype: torch.dtype,
    device: torch.device | str,
    numpy: bool = True,
    native: bool | None = None,
) -> FusedGuidance | None:
    """A FusedGuidance when every part of decoder and guidance is covered, else None.

    numpy: on the CPU, compute in NumPy (energies/fused_numpy.py; False: the torch code).
    native: its kinematics and collision loops in C (energies/fused_native.py); None: when they
    are built."""
    if guidance is None or type(decoder) is not JointPositionDecoder:
        return None
    robot = decoder.robot
    if type(robot) is not Panda or decoder.action_dim != 8:
        return None
    like = torch.zeros((), dtype=dtype, device=device)  # "cuda" names the tensors' "cuda:0"
    if robot.dtype != dtype or robot.sphere_radii.device != like.device:
        return None
    if decoder.unnormalize is not None and type(decoder.unnormalize) is not Unnormalizer:
        return None
    handlers: list[Callable[[RobotTrajectory, bool], tuple[Tensor, TermGradient]]] = []
    host_makers: list[Callable[..., Any] | None] = []
    for term in guidance.terms:
        fast = registry.acceleration(term.energy)
        handler = None if fast is None else fast.torch(term.energy, like)
        if fast is None or handler is None:
            return None  # the term's generic path: the sampler's autograd
        handlers.append(handler)
        host_makers.append(fast.numpy)
    host = None
    if numpy and like.device.type == "cpu" and all(m is not None for m in host_makers):
        pairs = [(m, h) for m, h in zip(host_makers, handlers, strict=True) if m is not None]
        host = HostStep(decoder, guidance, pairs, BOUND_MARGIN, native)
    return FusedGuidance(decoder, guidance, handlers, host)


# ------------------------------------------------------------------- the built-in terms' paths
def _collision(energy: CollisionEnergy, like: Tensor) -> _Collision | None:
    """The collision handler when every part of its field is covered, in the robot's dtype."""
    parts = _field_parts(energy.field)
    if parts is None:
        return None
    for f in parts:
        if isinstance(f, VoxelDistanceField) and (
            f.lower.dtype != like.dtype or f.lower.device != like.device
        ):
            return None
    return _Collision(energy, parts, like)


# A torch handler is made (energy, like: a 0-d tensor of the step's dtype and device) and called
# (trajectory, grad) -> ((B,) energy, TermGradient); None from the maker: not covered.
registry.accelerate(CollisionEnergy, Accelerated(_collision, host_collision))
registry.accelerate(AttractorEnergy, Accelerated(lambda e, like: _Attractor(e), host_attractor))
registry.accelerate(
    ApproachOrientationEnergy, Accelerated(lambda e, like: _Orientation(e), host_orientation)
)
registry.accelerate(DemoPathEnergy, Accelerated(lambda e, like: _DemoPath(e), host_demo_path))
