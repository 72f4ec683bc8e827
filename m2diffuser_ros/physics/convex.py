"""Convex pieces of an object part for contact: MuJoCo collides meshes as their convex hulls.

A convex part (a box, a can, a bottle) is its own hull. A hollow one (the shells of cups, mugs,
bowls, plates and pans; a mug's handle) would become a solid lump, and a rim grasp, one finger in
the cavity, would start inside it. Such parts (volume below ``min_ratio`` of their hull's) are cut
into cells of angular sectors about the part's vertical axis (as many as keep a sector's chord
within 1 mm of its arc: 14 for a cup, 24 for a plate) times horizontal slabs of ``slab`` m; each
cell's piece is the hull of the part's vertices and dense surface samples in it. The cavity is filled only inside a
cell that holds both the bottom and the wall, at most one slab above the bottom.
"""

from __future__ import annotations

import numpy as np
import trimesh

MIN_PIECE_THICKNESS = 0.001


def is_hollow(part: trimesh.Trimesh, min_ratio: float = 0.8) -> bool:
    """Whether the part's volume is below ``min_ratio`` of its convex hull's."""
    hull = abs(part.convex_hull.volume)
    return hull > 0 and abs(part.volume) < min_ratio * hull


def sector_count(radius: float, sagitta: float = 0.001, bounds: tuple[int, int] = (8, 24)) -> int:
    """Angular sectors for a ring of ``radius`` so that a sector's chord is within ``sagitta`` of the arc."""
    if radius <= sagitta:
        return bounds[0]
    return int(np.clip(np.ceil(np.pi / np.arccos(1.0 - sagitta / radius)), *bounds))


def convex_pieces(part: trimesh.Trimesh, sectors: int | None = None, slab: float = 0.015, samples: int = 6000,
                  min_ratio: float = 0.8, seed: int = 0) -> list[np.ndarray]:
    """Point sets (each (n, 3), object frame) whose hulls cover the part; [vertices] if it is convex.

    sectors: None chooses them from the part's radius (``sector_count``: chord within 1 mm)."""
    if not is_hollow(part, min_ratio):
        return [np.asarray(part.vertices, np.float64)]
    pts = np.vstack([part.vertices, part.sample(samples, seed=seed)])
    lo, hi = part.bounds
    centre = (lo[:2] + hi[:2]) / 2.0
    rel = pts[:, :2] - centre
    if sectors is None:
        sectors = sector_count(float(np.linalg.norm(rel, axis=1).max()))
    angle = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi)
    sector = np.minimum((angle / (2 * np.pi / sectors)).astype(int), sectors - 1)
    n_slabs = max(1, int(np.ceil((hi[2] - lo[2]) / slab - 1e-9)))
    layer = np.clip(((pts[:, 2] - lo[2]) / slab).astype(int), 0, n_slabs - 1)
    near_axis = np.linalg.norm(rel, axis=1) < 1e-6
    pieces = []
    for cell in np.unique(sector * n_slabs + layer):
        s, k = divmod(int(cell), n_slabs)
        sel = (sector == s) & (layer == k)
        # points on the sector's boundary planes belong to both neighbours: the pieces must touch
        edge = np.abs(np.mod(angle - (s + 1) * 2 * np.pi / sectors + np.pi, 2 * np.pi) - np.pi) < 1e-6
        sel |= ((sector == (s + 1) % sectors) & edge & (layer == k)) | (near_axis & (layer == k))
        cell_pts = pts[sel]
        if len(cell_pts) < 4:
            continue
        centred = cell_pts - cell_pts.mean(0)
        if np.linalg.svd(centred, compute_uv=False)[-1] / np.sqrt(len(cell_pts)) < MIN_PIECE_THICKNESS / 4:
            continue  # flat: no volume to collide with (its neighbours cover it)
        pieces.append(cell_pts)
    return pieces or [np.asarray(part.vertices, np.float64)]
