"""Forward kinematics of a serial chain in a few batched ops, with an analytic backward.

Built from a parsed pytorch-kinematics ``Chain`` (its static offsets, joint axes and types), for
chains whose movable joints form one line and whose fixed frames hang off it (ours: the holonomic
base, the 7 arm joints, the flange, fingers and TCP). pytorch-kinematics walks the tree one depth
level at a time (16 levels here, ~100 ops). Here every movable joint's local transform comes from one
affine combination of precomputed matrices, C·exp(ξ̂ q) = P0 + sin q·P1 + (1 - cos q)·P2 + q·P3,
then J - 1 chained matmuls and one matmul for all fixed frames: ~3x faster at 8 configurations.

Backward (``_SerialChainFunction``): with world twists Ξ_k = M_k ξ̂_k M_k⁻¹ of the moved joint frames
M_k, ∂T_f/∂q_k = Ξ_k T_f for every frame f after joint k, so ∂L/∂q_k = <Ξ_k, Σ_{f ≥ k} G_f T_fᵀ>,
where G = ∂L/∂T. The suffix sums are one matmul. First order only (no double backward).

It reads the chain's private tensors (``_static_offsets``, ``_direct_parent_idx``,
``_joint_indices_clamped``) of the pinned pytorch-kinematics 0.10.0; test_robot_kinematics.py checks
poses and gradients against ``forward_kinematics_tensor``, so an upgrade that changes them fails there.
"""

from __future__ import annotations

import pytorch_kinematics as pk
import torch

from .geometry import skew

_FIXED, _REVOLUTE = 0, 1  # pytorch-kinematics' joint_type_indices (2: prismatic)


class SerialChainFK:
    """FK of a serial chain: q (B, n_joints) -> world poses (B, F, 4, 4) of its F frames, in the
    frame order of the chain (``chain.idx_to_frame``), in one dtype and device."""

    def __init__(self, chain: pk.Chain, dtype: torch.dtype = torch.float32, device="cpu"):
        offsets = chain._static_offsets.to(torch.float64).cpu()  # (F, 4, 4): link offset @ joint offset
        parent = chain._direct_parent_idx.tolist()
        kind = chain.joint_type_indices.tolist()
        joint = chain._joint_indices_clamped.tolist()
        axes = chain.axes.to(torch.float64).cpu()
        eye = torch.eye(4, dtype=torch.float64)
        anchor, relative = [], []  # per frame: slot of its nearest moved ancestor (0: the world) and the pose in it
        movable = [f for f in range(len(parent)) if kind[f] != _FIXED]
        slot = {f: k + 1 for k, f in enumerate(movable)}
        for f, p in enumerate(parent):
            if kind[f] != _FIXED:
                anchor.append(slot[f])
                relative.append(eye)
            elif p < 0:
                anchor.append(0)
                relative.append(offsets[f])
            else:
                anchor.append(anchor[p])
                relative.append(relative[p] @ offsets[f])
        basis, local_axes, previous = [], [], 0
        for f in movable:
            p = parent[f]
            if (anchor[p] if p >= 0 else 0) != previous:
                raise ValueError(f"frame {chain.idx_to_frame[f]!r}: the movable joints do not form one serial chain")
            a = axes[joint[f]]
            E = torch.zeros(4, 4, 4, dtype=torch.float64)  # E0 + sin·E1 + (1 - cos)·E2 + q·E3 = exp(ξ̂ q)
            E[0] = eye
            if kind[f] == _REVOLUTE:
                K = skew(a)
                E[1, :3, :3], E[2, :3, :3] = K, K @ K
            else:
                E[3, :3, 3] = a
            before = relative[p] if p >= 0 else eye
            basis.append(before @ offsets[f] @ E)
            local_axes.append(a)
            previous = anchor[f]
        like = dict(dtype=dtype, device=device)
        self.num_frames = len(parent)
        self.joint_of = torch.tensor([joint[f] for f in movable], device=device)  # (J,) q column per moved frame
        self.basis = torch.stack(basis, 1).to(**like)  # (4, J, 4, 4)
        self.anchor = torch.tensor(anchor, device=device)  # (F,) slot 0 = world, k = moved frame k
        self.relative = torch.stack(relative).to(**like)  # (F, 4, 4)
        self.axes = torch.stack(local_axes).to(**like)  # (J, 3) joint axes in their moved frames
        self.revolute = torch.tensor([kind[f] == _REVOLUTE for f in movable], device=device)
        # after[k, f] = 1 when frame f moves with moved frame k + 1 (f's slot >= k + 1): the suffix sums of backward
        self.after = (self.anchor[None] >= torch.arange(1, len(movable) + 1, device=device)[:, None]).to(dtype)
        self.n_joints = chain.n_joints

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        """q (B, n_joints) -> (B, F, 4, 4); differentiable in q (analytic first-order backward)."""
        if q.requires_grad and torch.is_grad_enabled():
            return _SerialChainFunction.apply(q, self)
        return self._forward(q)[0]

    def _forward(self, q: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """(poses (B, F, 4, 4), moved joint frames (B, J, 4, 4))."""
        qj = q.index_select(-1, self.joint_of)[..., None, None]  # (B, J, 1, 1)
        P = self.basis
        local = P[0] + torch.sin(qj) * P[1] + (1.0 - torch.cos(qj)) * P[2] + qj * P[3]  # (B, J, 4, 4)
        moved = [local[:, 0]]
        for k in range(1, local.shape[1]):
            moved.append(moved[-1] @ local[:, k])
        moved = torch.stack(moved, 1)
        world = torch.eye(4, dtype=q.dtype, device=q.device).expand(q.shape[0], 1, 4, 4)
        slots = torch.cat([world, moved], 1)  # (B, J + 1, 4, 4)
        return slots.index_select(1, self.anchor) @ self.relative, moved

    def joint_gradient(self, poses: torch.Tensor, moved: torch.Tensor, grad: torch.Tensor) -> torch.Tensor:
        """∂L/∂q (B, n_joints) from ∂L/∂poses grad (B, F, 4, 4), the poses and the moved frames (B, J, 4, 4)."""
        batch = poses.shape[0]
        w = (grad[..., :3, :] @ poses.transpose(-1, -2)).reshape(batch, self.num_frames, 12)  # G_f T_fᵀ, rows 0-2
        w = (self.after @ w).reshape(batch, -1, 3, 4)  # (B, J, 3, 4): Σ over the frames after each joint
        axis = (moved[..., :3, :3] @ self.axes[..., None])[..., 0]  # (B, J, 3) world axes
        skew = torch.stack([w[..., 2, 1] - w[..., 1, 2], w[..., 0, 2] - w[..., 2, 0], w[..., 1, 0] - w[..., 0, 1]], -1)
        translation = w[..., :3, 3]
        revolute = (axis * skew).sum(-1) + (torch.cross(moved[..., :3, 3], axis, dim=-1) * translation).sum(-1)
        prismatic = (axis * translation).sum(-1)
        per_joint = torch.where(self.revolute, revolute, prismatic)  # (B, J)
        return per_joint.new_zeros(batch, self.n_joints).index_add_(1, self.joint_of, per_joint)


class _SerialChainFunction(torch.autograd.Function):
    @staticmethod
    def forward(ctx, q, fk: SerialChainFK):
        poses, moved = fk._forward(q.detach())
        ctx.fk = fk
        ctx.save_for_backward(poses, moved)
        return poses

    @staticmethod
    def backward(ctx, grad):
        poses, moved = ctx.saved_tensors
        return ctx.fk.joint_gradient(poses, moved, grad), None
