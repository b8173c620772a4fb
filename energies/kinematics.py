"""Batched forward kinematics of a kinematic tree with an analytic vector-Jacobian product.

The tree (frames, joint offsets, axes) is read from a URDF by pytorch-kinematics. Evaluation is
our own: one autograd node whose backward uses the geometric Jacobian (a joint's world axis and
origin), which costs a handful of batched tensor operations instead of autograd's hundreds of small
nodes. That is what keeps the guidance overhead per denoising step near a millisecond on a CPU.
pytorch-kinematics' own `forward_kinematics` is the independent reference in the tests.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import torch
from torch import Tensor

from energies.so3 import skew

JointType = Literal["fixed", "revolute", "prismatic"]


@dataclass(frozen=True)
class KinematicTree:
    """Frames in topological order (parents before children).

    Frame f's pose is T_world_f = T_world_parent(f) @ T_offset(f) @ motion(f, q), where motion is a
    rotation about `axis[f]` for a revolute joint and a translation along it for a prismatic one.
    """

    frame_names: tuple[str, ...]
    parent: tuple[int, ...]  # -1 for the root
    joint_type: tuple[JointType, ...]
    joint_slot: tuple[int, ...]  # index into the joint vector, -1 for fixed frames
    joint_names: tuple[str, ...]  # one per slot
    offset_rot: Tensor  # (F, 3, 3)
    offset_pos: Tensor  # (F, 3)
    axis: Tensor  # (F, 3), in the frame itself (zero for fixed frames)

    @property
    def num_joints(self) -> int:
        return len(self.joint_names)

    def frame_index(self, name: str) -> int:
        if name not in self.frame_names:
            raise KeyError(f"no frame {name!r}; frames are {list(self.frame_names)}")
        return self.frame_names.index(name)

    def to(self, dtype: torch.dtype, device: torch.device | str) -> KinematicTree:
        return replace(
            self,
            offset_rot=self.offset_rot.to(dtype=dtype, device=device),
            offset_pos=self.offset_pos.to(dtype=dtype, device=device),
            axis=self.axis.to(dtype=dtype, device=device),
        )

    def placed(self, T_world_root: Tensor) -> KinematicTree:
        """The same tree with its root frame moved by T_world_root (4, 4)."""
        T = T_world_root.to(self.offset_pos)
        rot = self.offset_rot.clone()
        pos = self.offset_pos.clone()
        rot[0] = T[:3, :3] @ self.offset_rot[0]
        pos[0] = T[:3, :3] @ self.offset_pos[0] + T[:3, 3]
        return replace(self, offset_rot=rot, offset_pos=pos)

    def descendants(self) -> Tensor:
        """(F, F) with [j, f] = 1 where frame f is frame j or lies below it."""
        count = len(self.frame_names)
        below = torch.zeros(
            count, count, dtype=self.offset_pos.dtype, device=self.offset_pos.device
        )
        for f in range(count):
            node = f
            while node >= 0:
                below[node, f] = 1.0
                node = self.parent[node]
        return below


def tree_from_pytorch_kinematics(chain, root: str) -> KinematicTree:
    """Reads the frames of a pytorch-kinematics chain below `root` into float64 tensors."""
    import pytorch_kinematics as pk  # noqa: F401  (the chain's type)

    # pytorch-kinematics parses origins in float32 (errors ~1e-7 m); we evaluate in any dtype.
    chain = chain.to(dtype=torch.float64)
    names: list[str] = []
    parents: list[int] = []
    types: list[JointType] = []
    slots: list[int] = []
    joint_names: list[str] = []
    rots: list[Tensor] = []
    poss: list[Tensor] = []
    axes: list[Tensor] = []

    def visit(frame, parent_index: int) -> None:
        joint = frame.joint
        kind: JointType = (
            joint.joint_type if joint.joint_type in ("revolute", "prismatic") else "fixed"
        )
        if joint.offset is None:
            offset = torch.eye(4, dtype=torch.float64)
        else:
            offset = joint.offset.get_matrix()[0].to(torch.float64)
        index = len(names)
        names.append(frame.name)
        parents.append(parent_index)
        types.append(kind)
        if kind == "fixed":
            slots.append(-1)
            axes.append(torch.zeros(3, dtype=torch.float64))
        else:
            slots.append(len(joint_names))
            joint_names.append(joint.name)
            axis = joint.axis.to(torch.float64)
            axes.append(axis / axis.norm())
        rots.append(offset[:3, :3])
        poss.append(offset[:3, 3])
        for child in frame.children:
            visit(child, index)

    visit(chain.find_frame(root), -1)
    return KinematicTree(
        tuple(names),
        tuple(parents),
        tuple(types),
        tuple(slots),
        tuple(joint_names),
        torch.stack(rots),
        torch.stack(poss),
        torch.stack(axes),
    )


@dataclass(frozen=True)
class _Plan:
    """Constants that turn joint values into every frame's world transform in a few ops.

    Revolute: offset @ Rot(axis, q) = offset @ (I + sin q K + (1 - cos q) K^2) (Rodrigues), so the
    local rotation is A + sin q B + (1 - cos q) C with A, B, C precomputed. Prismatic: the offset's
    translation plus q times the axis in the parent frame.

    Fixed frames between a frame and its nearest moving ancestor (its anchor) are constants, so they
    are multiplied into A, B, C and the slide term ahead of time: T_world_f = T_world_anchor @
    (A + sin q B + ...), and the frames sharing an anchor take one batched matmul. The Panda's 13
    frames take 7 sequential matmuls instead of 12.
    """

    base: Tensor  # (F, 4, 4) anchor-to-frame transforms at q = 0
    sin_term: Tensor  # (F, 4, 4)
    cos_term: Tensor  # (F, 4, 4)
    slide_term: Tensor  # (F, 4, 4)
    frame_slot: Tensor  # (F,) joint slot per frame, 0 for fixed frames (their terms are zero)
    revolute: Tensor  # (F,) 1.0 for revolute frames
    moving_frames: Tensor  # (J,) the frame each joint slot drives
    groups: tuple[tuple[int, tuple[int, ...]], ...]  # (anchor or -1, frames), anchors first
    order: Tensor  # (F,) where each frame lands in the groups' concatenation
    in_order: bool  # the concatenation is already frame order (then `order` is not applied)


def _plan(tree: KinematicTree) -> _Plan:
    count = len(tree.frame_names)
    dtype, device = tree.offset_pos.dtype, tree.offset_pos.device
    base = torch.zeros(count, 4, 4, dtype=dtype, device=device)
    base[:, :3, :3] = tree.offset_rot
    base[:, :3, 3] = tree.offset_pos
    base[:, 3, 3] = 1.0
    sin_term = torch.zeros_like(base)
    cos_term = torch.zeros_like(base)
    slide_term = torch.zeros_like(base)
    slot = torch.zeros(count, dtype=torch.long, device=device)
    revolute = torch.zeros(count, dtype=dtype, device=device)
    moving = torch.zeros(tree.num_joints, dtype=torch.long, device=device)
    for f, kind in enumerate(tree.joint_type):
        if kind == "fixed":
            continue
        slot[f] = tree.joint_slot[f]
        moving[tree.joint_slot[f]] = f
        if kind == "revolute":
            k = skew(tree.axis[f])
            sin_term[f, :3, :3] = tree.offset_rot[f] @ k
            cos_term[f, :3, :3] = tree.offset_rot[f] @ k @ k
            revolute[f] = 1.0
        else:
            slide_term[f, :3, 3] = tree.offset_rot[f] @ tree.axis[f]
    # Fold each frame's fixed ancestors up to its anchor into its terms (parents come first).
    anchor = [-1] * count
    prefix = [torch.eye(4, dtype=dtype, device=device) for _ in range(count)]
    for f, parent in enumerate(tree.parent):
        if parent < 0:
            continue
        if tree.joint_type[parent] == "fixed":
            anchor[f] = anchor[parent]
            prefix[f] = prefix[parent] @ base[parent]
        else:
            anchor[f] = parent
    for f in range(count):
        base[f] = prefix[f] @ base[f]
        sin_term[f] = prefix[f] @ sin_term[f]
        cos_term[f] = prefix[f] @ cos_term[f]
        slide_term[f] = prefix[f] @ slide_term[f]
    grouped: dict[int, list[int]] = {}
    for f in range(count):  # frames in order, so a group's anchor is placed before the group
        grouped.setdefault(anchor[f], []).append(f)
    groups = tuple((a, tuple(frames)) for a, frames in grouped.items())
    flat = [f for _, frames in groups for f in frames]
    order = torch.tensor([flat.index(f) for f in range(count)], dtype=torch.long, device=device)
    in_order = flat == list(range(count))
    return _Plan(
        base, sin_term, cos_term, slide_term, slot, revolute, moving, groups, order, in_order
    )


def _evaluate(tree: KinematicTree, plan: _Plan, q: Tensor) -> Tensor:
    """q (N, J) -> world transforms (N, F, 4, 4)."""
    value = q.index_select(1, plan.frame_slot)[..., None, None]  # (N, F, 1, 1)
    local = (
        plan.base
        + torch.sin(value) * plan.sin_term
        + (1.0 - torch.cos(value)) * plan.cos_term
        + value * plan.slide_term
    )
    world: dict[int, Tensor] = {}
    parts: list[Tensor] = []
    for anchor, frames in plan.groups:
        if frames == tuple(range(frames[0], frames[-1] + 1)):
            block = local[:, frames[0] : frames[-1] + 1]
        else:
            block = local[:, list(frames)]
        if anchor >= 0:
            block = world[anchor][:, None] @ block
        parts.append(block)
        for i, f in enumerate(frames):
            world[f] = block[:, i]
    stacked = torch.cat(parts, 1)
    return stacked if plan.in_order else stacked.index_select(1, plan.order)


def _frames_and_points(
    tree: KinematicTree, plan: _Plan, q: Tensor, point_matrix: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """q (N, J) -> rotations (N, F, 3, 3), origins (N, F, 3), points (N, P, 3)."""
    transforms = _evaluate(tree, plan, q)
    n, frames = transforms.shape[:2]
    # Every frame's [R | t] side by side, times the (F*4, P) point matrix: one matmul.
    side_by_side = transforms[:, :, :3, :].permute(0, 2, 1, 3).reshape(n, 3, frames * 4)
    points = (side_by_side @ point_matrix).transpose(1, 2)
    return transforms[..., :3, :3], transforms[..., :3, 3], points


def _joint_vjp(
    plan: _Plan,
    rot: Tensor,
    pos: Tensor,
    descendants: Tensor,
    axis: Tensor,
    point_matrix: Tensor,
    grad_rot: Tensor | None,
    grad_pos: Tensor,
    grad_points: Tensor,
) -> Tensor:
    """The gradient (N, J) of the joints from gradients on frame rotations (None: zero), frame
    origins and points.

    A point p below joint j moves by a x (p - o) per radian (a: world axis, o: joint origin) and a
    frame rotation R by skew(a) R; a prismatic joint moves points by a per metre.
    """
    n, frames = pos.shape[:2]
    # Points pass their gradient to their frame's [R | t] (the transpose of the forward matmul).
    grad_frame = grad_points.transpose(1, 2).reshape(n * 3, -1) @ point_matrix.T
    grad_frame = grad_frame.view(n, 3, frames, 4)
    grad_frame = grad_frame.permute(0, 2, 1, 3)
    grad_rot = grad_frame[..., :3] if grad_rot is None else grad_rot + grad_frame[..., :3]
    grad_pos = grad_pos + grad_frame[..., 3]
    force = grad_pos
    # vex of the skew part of R Gᵀ is Σ_k R[:, k] × G[:, k] over columns: one op, no matmul
    twist = torch.linalg.cross(rot, grad_rot, dim=-2).sum(-1)
    moment = torch.linalg.cross(pos, grad_pos) + twist
    frames_moved = plan.moving_frames
    below = descendants.index_select(0, frames_moved)  # (J, F)
    force_below = torch.einsum("jf,nfc->njc", below, force)
    moment_below = torch.einsum("jf,nfc->njc", below, moment)
    axis_world = torch.einsum(
        "njab,jb->nja", rot.index_select(1, frames_moved), axis.index_select(0, frames_moved)
    )
    about_joint = moment_below - torch.linalg.cross(pos.index_select(1, frames_moved), force_below)
    revolute = plan.revolute.index_select(0, frames_moved)[:, None]
    effort = revolute * about_joint + (1.0 - revolute) * force_below
    return (axis_world * effort).sum(-1)


class _TreeForward(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q, tree, plan, descendants, point_matrix):  # type: ignore[override]
        rot, pos, points = _frames_and_points(tree, plan, q, point_matrix)
        ctx.plan = plan
        ctx.save_for_backward(rot, pos, descendants, tree.axis, point_matrix)
        return rot, pos, points

    @staticmethod
    @torch.autograd.function.once_differentiable
    def backward(ctx, grad_rot, grad_pos, grad_points):  # type: ignore[override]
        rot, pos, descendants, axis, point_matrix = ctx.saved_tensors
        grad_q = _joint_vjp(
            ctx.plan, rot, pos, descendants, axis, point_matrix, grad_rot, grad_pos, grad_points
        )
        return grad_q, None, None, None, None


class TreeKinematics:
    """Forward kinematics of a tree plus points fixed to its frames (e.g. collision spheres)."""

    def __init__(self, tree: KinematicTree, point_frame: Tensor, point_local: Tensor) -> None:
        self.tree = tree
        self.point_frame = point_frame.long()
        self.point_local = point_local
        self._descendants = tree.descendants()
        self._plan = _plan(tree)
        # (F*4, P): column p holds point p's homogeneous local coordinates in its frame's rows.
        count = len(tree.frame_names)
        matrix = torch.zeros(count, 4, point_local.shape[0], dtype=point_local.dtype)
        columns = torch.arange(point_local.shape[0])
        frame_of_point = self.point_frame.cpu()
        matrix[frame_of_point, :3, columns] = point_local.cpu()
        matrix[frame_of_point, 3, columns] = 1.0
        self._point_matrix = matrix.reshape(count * 4, -1).to(point_local.device)

    def to(self, dtype: torch.dtype, device: torch.device | str) -> TreeKinematics:
        return TreeKinematics(
            self.tree.to(dtype, device),
            self.point_frame.to(device),
            self.point_local.to(dtype=dtype, device=device),
        )

    def __call__(self, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """q (N, J) -> frame rotations (N, F, 3, 3), frame origins (N, F, 3), points (N, P, 3)."""
        if q.ndim != 2 or q.shape[1] != self.tree.num_joints:
            raise ValueError(f"q must be (N, {self.tree.num_joints}), got {tuple(q.shape)}")
        q = q.to(self.point_local.dtype)
        result = _TreeForward.apply(q, self.tree, self._plan, self._descendants, self._point_matrix)
        return result  # type: ignore[return-value]

    def evaluate(self, q: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        """As calling it, without autograd (q (N, J) in the kinematics' dtype): for code that
        takes its gradient with vjp() instead of a graph."""
        return _frames_and_points(self.tree, self._plan, q, self._point_matrix)

    def vjp(
        self,
        rot: Tensor,
        pos: Tensor,
        grad_rot: Tensor | None,
        grad_pos: Tensor,
        grad_points: Tensor,
    ) -> Tensor:
        """(N, J) joint gradient of evaluate()'s outputs (rot, pos) from gradients on frame
        rotations (N, F, 3, 3) or None, frame origins (N, F, 3) and points (N, P, 3)."""
        return _joint_vjp(
            self._plan,
            rot,
            pos,
            self._descendants,
            self.tree.axis,
            self._point_matrix,
            grad_rot,
            grad_pos,
            grad_points,
        )
