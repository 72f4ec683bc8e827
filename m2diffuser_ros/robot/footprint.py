"""The base body's footprint on the floor: points filling it, and where a base configuration puts them.

The base body (the URDF's ``base_link`` box, 0.60 x 0.50 m) stands on the floor, so whatever it can hit
is on the floor map (scene/floor.py). Its clearance is the smallest distance of the map over points that
fill the footprint: the outline every ``spacing`` and the inside on the same grid, so an obstacle thinner
than the body (a leg under it) is inside the point set, not between its points.
"""

from __future__ import annotations

import numpy as np
import torch

from .geometry import Primitive


def footprint_box(primitives: list[Primitive], link: str = "base_link") -> tuple[np.ndarray, np.ndarray]:
    """(centre (2,), half extents (2,)) in the base frame of the link's box primitives, merged into one box."""
    boxes = [p for p in primitives if p.link == link and p.kind == "box"]
    if not boxes:
        raise ValueError(f"the robot has no box primitive on {link!r} to take the base's footprint from")
    corners = []
    for p in boxes:
        hx, hy = 0.5 * p.size[0], 0.5 * p.size[1]
        local = np.array([[sx * hx, sy * hy, 0.0, 1.0] for sx in (-1, 1) for sy in (-1, 1)])
        corners.append((p.transform @ local.T).T[:, :2])
    corners = np.concatenate(corners)
    lower, upper = corners.min(0), corners.max(0)
    return 0.5 * (lower + upper), 0.5 * (upper - lower)


def footprint_points(centre: np.ndarray, half: np.ndarray, spacing: float = 0.02) -> np.ndarray:
    """(M, 2) points on a grid of ``spacing`` (m) filling the box centre ± half, its outline included."""
    axes = [np.linspace(-h, h, max(2, int(np.ceil(2 * h / spacing)) + 1)) for h in half]
    gx, gy = np.meshgrid(*axes, indexing="ij")
    return np.stack([gx.ravel(), gy.ravel()], -1) + centre


def place_footprint(base: torch.Tensor, local: torch.Tensor) -> torch.Tensor:
    """Floor points (..., M, 2) of footprint points local (M, 2) at base configurations (..., 3) = x, y, yaw."""
    c, s = torch.cos(base[..., 2:3]), torch.sin(base[..., 2:3])  # (..., 1)
    x = base[..., 0:1] + c * local[:, 0] - s * local[:, 1]
    y = base[..., 1:2] + s * local[:, 0] + c * local[:, 1]
    return torch.stack([x, y], -1)
