"""Human demo path: monotonic alignment of the predicted waypoints to a wrist path, then a pull.

The alignment is the paper's Algorithm 1 (alignment="paper", the default), per chunk:

    k_curr ← progress                     # earliest reference point still allowed
    for i = 1 … H:                        # predicted end-effector waypoints, in order
        k* ← argmin_{k ≥ k_curr} ‖x_i − h_k‖
        match (i, k*);  k_curr ← k*       # the same point may match consecutive waypoints
        if k_curr = M − 1: stop           # reached the end: x_{i+1} … x_H stay unmatched

so a robot slower than the person waits on the path instead of being pulled ahead of it.
alignment="strict" is our earlier reading: after a match j ← k* + 1, one new reference point per
waypoint, and it stops when the reference is exhausted (j = M) before matching.

With a `window` (metres), k is also limited to the points at most that far along the path beyond
h_{k_curr}: a path that comes back near where it passed before (reach in, pull out) then cannot be
cut short by matching its end to a waypoint at its start. The window is a length, not a time, so
the person's speed still does not matter.

Energy: Σ_matched ‖x_i − h_k(i)‖² / (2σ_H²). The alignment is a discrete choice made without
gradient; the energy is differentiable in x. Between chunks, `advance_progress` moves the progress
index along the reference points that the executed waypoints matched, so a replan continues along
the path instead of starting over. Timestamps of the reference are not used: the matching is by
place, so a person's different speed does not matter.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np
import torch
from annotated_types import MinLen
from torch import Tensor

from energies import fused_native
from energies.terms.inputs import BuildInputs
from energies.trajectory import RobotTrajectory
from energies.validation import Count, FieldError, Form, NonNegative, Number, Positive, Text, Vec3

Alignment = Literal["paper", "strict"]
ALIGNMENTS: tuple[Alignment, ...] = ("paper", "strict")


def monotonic_alignment(
    points: Tensor,
    path: Tensor,
    start: int = 0,
    window: float | None = None,
    alignment: Alignment = "paper",
) -> tuple[Tensor, Tensor]:
    """points (B, H, 3), path (M, 3) -> matched reference index (B, H) and matched mask (B, H).

    Unmatched waypoints carry index M − 1 (a valid index, masked out). Computed by align() on
    the host: a discrete choice made without gradient, a loop over the horizon, which costs far
    less as align's C loop than as torch operations."""
    if path.ndim != 2 or path.shape[1] != 3 or path.shape[0] == 0:
        raise ValueError(f"path must be (M, 3) with M >= 1, got shape {tuple(path.shape)}")
    if points.ndim != 3 or points.shape[-1] != 3:
        raise ValueError(f"points must be (B, H, 3), got shape {tuple(points.shape)}")
    # the path in the points' dtype first, as the energy reads it
    host_path = path.detach().to(points.dtype).cpu().numpy()
    index, matched = align(points.detach().cpu().numpy(), host_path, start, window, alignment)
    return torch.from_numpy(index).to(points.device), torch.from_numpy(matched).to(points.device)


def align(
    points: np.ndarray,
    path: np.ndarray,
    start: int = 0,
    window: float | None = None,
    alignment: Alignment = "paper",
) -> tuple[np.ndarray, np.ndarray]:
    """monotonic_alignment on arrays: points (B, H, 3), path (M, 3) -> index (B, H) int64 and
    matched (B, H) bool. k* has the least squared distance (dx² + dy²) + dz² in float64, the
    first on ties; the C loop (energies/fused_kernel.c) when built, the same steps in NumPy."""
    if alignment not in ALIGNMENTS:
        raise ValueError(f"alignment must be one of {ALIGNMENTS}, got {alignment!r}")
    if window is not None and not window >= 0.0:
        raise ValueError(f"window must be None or >= 0 metres, got {window}")
    points = np.ascontiguousarray(points, dtype=np.float64)
    path = np.ascontiguousarray(path, dtype=np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))])
    if fused_native.available():
        return fused_native.align(points, path, arc, start, window, alignment == "paper")
    count = path.shape[0]
    batch, horizon = points.shape[:2]
    d = points[:, :, None, :] - path[None, None]
    distance = (d[..., 0] * d[..., 0] + d[..., 1] * d[..., 1]) + d[..., 2] * d[..., 2]
    order = np.arange(count)
    rows = np.arange(batch)
    # paper: nxt = k_curr, and a chunk is done once it matched M − 1; strict: nxt = j.
    nxt = np.full(batch, int(start), dtype=np.int64)
    done = nxt >= count
    index = np.full((batch, horizon), count - 1, dtype=np.int64)
    matched = np.zeros((batch, horizon), dtype=bool)
    for i in range(horizon):
        remaining = ~done
        if not remaining.any():
            break
        banned = order[None] < nxt[:, None]
        if window is not None:
            here = arc[np.minimum(nxt, count - 1)]
            banned |= arc[None] > here[:, None] + window
        best = np.where(banned, np.inf, distance[:, i]).argmin(-1)
        # Every allowed distance infinite: argmin's first is maybe banned; the first allowed.
        best = np.where(banned[rows, np.minimum(best, count - 1)], nxt, best)
        index[remaining, i] = best[remaining]
        matched[:, i] = remaining
        if alignment == "paper":
            nxt = np.where(remaining, best, nxt)
            done = done | (remaining & (best == count - 1))
        else:
            nxt = np.where(remaining, best + 1, nxt)
            done = nxt >= count
    return index, matched


def advance_progress(
    path: Tensor,
    executed: Tensor,
    start: int,
    window: float | None = None,
    alignment: Alignment = "paper",
) -> int:
    """New progress index after the robot executed the waypoints `executed` (K, 3): the last
    matched reference point (paper: it may be matched again) or the one after it (strict)."""
    if executed.shape[0] == 0:
        return int(start)
    index, matched = monotonic_alignment(executed[None], path, start, window, alignment)
    if not bool(matched.any()):
        return int(start)
    last = int(index[0][matched[0]].max())
    return last if alignment == "paper" else last + 1


@dataclass(frozen=True)
class DemoPathEnergy:
    """Σ over matched waypoints of ‖x_i − h_k(i)‖² / (2σ_H²) (see the module doc)."""

    path: Tensor  # (M, 3) world-frame wrist positions
    sigma: float = 0.05  # σ_H, metres
    progress: int = 0  # first reference index still to be matched
    window: float | None = None  # metres along the path a match may jump ahead (None: any)
    alignment: Alignment = "paper"

    def __post_init__(self) -> None:
        if not self.sigma > 0:
            raise ValueError(f"DemoPathEnergy.sigma must be > 0 metres, got {self.sigma}")
        if self.window is not None and not self.window > 0:
            raise ValueError(f"DemoPathEnergy.window must be > 0 metres or None, got {self.window}")
        if self.alignment not in ALIGNMENTS:
            raise ValueError(
                f"DemoPathEnergy.alignment must be one of {ALIGNMENTS}, got {self.alignment!r}"
            )
        if not 0 <= self.progress <= self.path.shape[0]:
            raise ValueError(
                f"DemoPathEnergy.progress must be in [0, {self.path.shape[0]}], got {self.progress}"
            )

    def matched_offsets(self, x: Tensor) -> tuple[Tensor, Tensor]:
        """x − h_k(i) (B, H, 3) for waypoints x (B, H, 3), and the matched mask (B, H) in x's
        dtype; the alignment is made without gradient, the offsets carry x's."""
        path = self.path.to(x)
        index, matched = monotonic_alignment(x, path, self.progress, self.window, self.alignment)
        return x - path[index], matched.to(x.dtype)

    def energy_of(self, offset: Tensor, mask: Tensor) -> Tensor:
        """(B,) Σ over matched waypoints of ‖offset‖² / (2σ_H²), from matched_offsets."""
        per_waypoint = (offset * offset).sum(-1) * mask
        return per_waypoint.sum(-1) / (2.0 * self.sigma**2)

    def __call__(self, trajectory: RobotTrajectory) -> Tensor:
        return self.energy_of(*self.matched_offsets(trajectory.ee_pos))


@dataclass(frozen=True)
class DemoPathTerm:
    """The demo path's entry in a guidance config (kind "demo_path")."""

    path: Annotated[tuple[Vec3, ...], MinLen(1), Form("a non-empty list of [x, y, z] points")]
    name: Text = "demo"
    weight: NonNegative = 1.0
    sigma: Positive = 0.05
    progress: Count = 0
    timestamps: tuple[Number, ...] | None = None
    window: Positive | None = None  # metres; see DemoPathEnergy
    alignment: Alignment = "paper"
    kind: Literal["demo_path"] = "demo_path"

    def check(self) -> None:
        stamps = self.timestamps
        if stamps is not None and (
            len(stamps) != len(self.path)
            or any(b < a for a, b in zip(stamps, stamps[1:], strict=False))
        ):
            form = f"must be null or {len(self.path)} non-decreasing seconds"
            raise FieldError("timestamps", form, list(stamps))
        if self.progress > len(self.path):
            form = f"must be at most the path length {len(self.path)}"
            raise FieldError("progress", form, self.progress)


def build_demo_path(term: DemoPathTerm, inputs: BuildInputs) -> DemoPathEnergy:
    path = torch.tensor(term.path, dtype=torch.float64)
    return DemoPathEnergy(path, term.sigma, term.progress, term.window, term.alignment)
