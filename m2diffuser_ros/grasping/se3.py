"""SE(3) helpers for grasp poses (4, 4): exponential of rotation vectors, perturbations.

Tangent convention (body frame): δ = (v, ω) moves H = (R, t) to (R·Exp(ω), t + R·ℓ·v), with ℓ the
translation scale (m per tangent unit), so translation and rotation noise are both O(1) numbers.
"""

from __future__ import annotations

import numpy as np
import torch

from ..robot.geometry import skew


def so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rotation matrices (..., 3, 3) of rotation vectors (..., 3) (exact, differentiable)."""
    return torch.linalg.matrix_exp(skew(w))


def perturb(poses: torch.Tensor, delta: torch.Tensor, translation_scale: float) -> torch.Tensor:
    """Poses (..., 4, 4) moved by body-frame tangents δ (..., 6) = (v, ω): see the module docstring."""
    R, t = poses[..., :3, :3], poses[..., :3, 3]
    out = poses.clone()
    out[..., :3, :3] = R @ so3_exp(delta[..., 3:])
    out[..., :3, 3] = t + (R @ (translation_scale * delta[..., :3, None]))[..., 0]
    return out


def rotation_angle(Ra: torch.Tensor, Rb: torch.Tensor) -> torch.Tensor:
    """Angle (rad) between rotation stacks (..., 3, 3)."""
    cos = ((Ra * Rb).sum((-1, -2)) - 1.0) / 2.0
    return torch.arccos(cos.clamp(-1.0, 1.0))


def random_unit_vectors(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def yaw_matrix(yaw: np.ndarray) -> np.ndarray:
    """(n,) -> (n, 4, 4) rotations about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.zeros((len(yaw), 4, 4))
    T[:, 0, 0], T[:, 0, 1], T[:, 1, 0], T[:, 1, 1] = c, -s, s, c
    T[:, 2, 2] = T[:, 3, 3] = 1.0
    return T


def fixed_perturbation(poses: np.ndarray, rng: np.random.Generator, distance: float, angle: float) -> np.ndarray:
    """Poses (n, 4, 4) moved by exactly ``distance`` (m, random direction) and rotated by exactly
    ``angle`` (rad, random axis, about the TCP) — the descent test's starting poses."""
    from scipy.spatial.transform import Rotation

    out = poses.copy()
    n = len(poses)
    out[:, :3, 3] += distance * random_unit_vectors(rng, n)
    out[:, :3, :3] = poses[:, :3, :3] @ Rotation.from_rotvec(angle * random_unit_vectors(rng, n)).as_matrix()
    return out
