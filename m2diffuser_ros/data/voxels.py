"""Privileged geometry for the expert: solid occupancy of the ground-truth meshes and its SDFs.

Occupancy grids are aligned to a world lattice whose voxel centres are integer multiples of the
pitch. Analytic boxes are filled exactly (voxel centre inside the box). Other meshes get their surface
voxels (each face sampled at half the pitch, as trimesh's subdivision voxeliser does, without its cost)
with the enclosed holes filled. A count grid (how many parts cover a voxel) lets one object be removed
from a patch without punching holes in the support it stands on.

The SDFs themselves are the scene package's ``SceneSDF.from_occupancy``; ``CompositeSDF`` only
switches between a global grid and a local patch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import trimesh
from scipy import ndimage

from ..scene.sdf import SceneSDF
from .layouts import Layout, Part


@dataclass(frozen=True)
class GridFrame:
    """A lattice box: origin (3,) is the centre of voxel (0, 0, 0); shape (3,) voxels; pitch (m)."""

    origin: np.ndarray
    shape: tuple[int, int, int]
    pitch: float

    @classmethod
    def covering(cls, lo, hi, pitch: float) -> GridFrame:
        i0 = np.floor(np.asarray(lo, float) / pitch).astype(int)
        i1 = np.ceil(np.asarray(hi, float) / pitch).astype(int)
        return cls(i0 * pitch, tuple(int(n) for n in (i1 - i0 + 1)), float(pitch))

    @property
    def upper(self) -> np.ndarray:
        return self.origin + (np.asarray(self.shape) - 1) * self.pitch

    def centres(self, i0: np.ndarray, i1: np.ndarray) -> np.ndarray:
        """Voxel centres of the local index box [i0, i1) -> (nx, ny, nz, 3)."""
        axes = [self.origin[k] + self.pitch * np.arange(i0[k], i1[k]) for k in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), -1)


def _box_voxels(frame: GridFrame, box: tuple[float, ...]) -> tuple[np.ndarray, np.ndarray] | None:
    """Local index box and mask of the voxels whose centres lie inside an upright box."""
    cx, cy, cz, sx, sy, sz, yaw = box
    c, s = np.cos(yaw), np.sin(yaw)
    hx, hy = abs(c) * sx / 2 + abs(s) * sy / 2, abs(s) * sx / 2 + abs(c) * sy / 2
    lo = np.array([cx - hx, cy - hy, cz - sz / 2])
    hi = np.array([cx + hx, cy + hy, cz + sz / 2])
    i0 = np.clip(np.ceil((lo - frame.origin) / frame.pitch - 1e-9).astype(int), 0, frame.shape)
    i1 = np.clip(np.floor((hi - frame.origin) / frame.pitch + 1e-9).astype(int) + 1, 0, frame.shape)
    if (i1 <= i0).any():
        return None
    p = frame.centres(i0, i1) - np.array([cx, cy, cz])
    u = c * p[..., 0] + s * p[..., 1]
    v = -s * p[..., 0] + c * p[..., 1]
    eps = 1e-9
    mask = (np.abs(u) <= sx / 2 + eps) & (np.abs(v) <= sy / 2 + eps) & (np.abs(p[..., 2]) <= sz / 2 + eps)
    return np.stack([i0, i1]), mask


def _surface_grid(mesh: trimesh.Trimesh, pitch: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense bool grid of the voxels the surface passes through, over the mesh's bounds, and the world lattice
    index (3,) of its voxel (0, 0, 0) (voxel centre = index * pitch).

    Each face is sampled on a barycentric lattice with steps of at most pitch / 2 (trimesh's
    ``voxelize_subdivide`` edge length), at a level chosen per face from its longest edge: no subdivision,
    no row sorting. The vertices are lattice points, so the grid's faces all hold a surface voxel.
    """
    lo = np.rint(mesh.bounds[0] / pitch).astype(np.int64)
    occupied = np.zeros(np.rint(mesh.bounds[1] / pitch).astype(np.int64) - lo + 1, bool)
    tri = np.asarray(mesh.vertices, float)[np.asarray(mesh.faces)]  # (F, 3, 3)
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=-1).max(1)
    levels = np.ceil(np.log2(np.maximum(longest / (pitch / 2), 1.0))).astype(int)
    for level in np.unique(levels):
        n = 2 ** int(level)
        i, j = np.nonzero(np.add.outer(np.arange(n + 1), np.arange(n + 1)) <= n)
        t = tri[levels == level]
        a = t[:, None, 0]
        pts = a + (i / n)[None, :, None] * (t[:, None, 1] - a) + (j / n)[None, :, None] * (t[:, None, 2] - a)
        idx = np.rint(pts.reshape(-1, 3) / pitch).astype(np.int64) - lo
        occupied[idx[:, 0], idx[:, 1], idx[:, 2]] = True
    return occupied, lo


def surface_voxels(mesh: trimesh.Trimesh, pitch: float) -> np.ndarray:
    """(N, 3) world lattice indices (voxel centre = index * pitch) of the voxels the surface passes through."""
    if len(mesh.faces) == 0:
        return np.zeros((0, 3), np.int64)
    occupied, lo = _surface_grid(mesh, pitch)
    return np.argwhere(occupied) + lo


def _mesh_voxels(frame: GridFrame, mesh: trimesh.Trimesh) -> np.ndarray:
    """(N, 3) unique local indices of the solid voxels of a mesh (surface voxels + enclosed holes filled)."""
    if len(mesh.faces) == 0:
        return np.zeros((0, 3), np.int64)
    occupied, lo = _surface_grid(mesh, frame.pitch)
    idx = np.argwhere(ndimage.binary_fill_holes(occupied)) + lo - np.rint(frame.origin / frame.pitch).astype(np.int64)
    keep = ((idx >= 0) & (idx < np.asarray(frame.shape))).all(1)
    return idx[keep]


def rasterize(frame: GridFrame, parts: list[Part]) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Count grid (uint8, frame.shape) of the parts and, per object owner, its (N, 3) voxel indices."""
    count = np.zeros(frame.shape, np.uint8)
    owned: dict[str, list[np.ndarray]] = {}
    lo, hi = frame.origin - frame.pitch, frame.upper + frame.pitch
    for part in parts:
        b = part.mesh.bounds
        if (b[1] < lo).any() or (b[0] > hi).any():
            continue
        if part.box is not None:
            res = _box_voxels(frame, part.box)
            if res is None:
                continue
            (i0, i1), mask = res
            count[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]] += mask
            if part.group == "object":
                owned.setdefault(part.owner, []).append(np.argwhere(mask) + i0)
        else:
            idx = _mesh_voxels(frame, part.mesh)
            np.add.at(count, tuple(idx.T), 1)
            if part.group == "object":
                owned.setdefault(part.owner, []).append(idx)
    return count, {k: np.unique(np.concatenate(v), axis=0) for k, v in owned.items()}


def occupancy_sdf(frame: GridFrame, occupancy: np.ndarray) -> SceneSDF:
    return SceneSDF.from_occupancy(occupancy, frame.origin.astype(np.float64), frame.pitch)


class CompositeSDF:
    """A global SDF with local patches overriding it inside their inner boxes.

    Inside ``inner_lo..inner_hi`` of a patch the patch's value is used; elsewhere the global one.
    Valid for distances below the patch margin (callers only use hinge values below it).
    """

    def __init__(self, base: SceneSDF, patches: list[tuple[SceneSDF, np.ndarray, np.ndarray]] = ()):
        self.base = base
        self.patches = [(sdf, torch.as_tensor(lo, dtype=torch.float32), torch.as_tensor(hi, dtype=torch.float32))
                        for sdf, lo, hi in patches]

    def query(self, points: torch.Tensor) -> torch.Tensor:
        """Signed distances (...) for world points (..., 3)."""
        return self.patched(self.base.query(points), points)

    def patched(self, distance: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Base distances (...) at points (..., 3) with the patches' values where they apply (only those
        points are queried), for callers that queried the base for a larger batch at once."""
        for sdf, lo, hi in self.patches:
            inside = ((points >= lo.to(points)) & (points <= hi.to(points))).all(-1).nonzero(as_tuple=True)
            if inside[0].numel():
                distance = distance.index_put(inside, sdf.query(points[inside]))
        return distance


@dataclass
class LayoutGeometry:
    """Per-layout privileged geometry: the global count grid, its SDF and per-object patches."""

    layout: Layout
    frame: GridFrame
    count: np.ndarray
    object_voxels: dict[str, np.ndarray]
    sdf: SceneSDF
    patch_margin: float
    fine_pitch: float

    @classmethod
    def build(cls, layout: Layout, pitch: float = 0.02, z_max: float = 2.0, patch_margin: float = 0.1,
              fine_pitch: float = 0.005) -> LayoutGeometry:
        W, D, _ = layout.room
        t = 0.12
        frame = GridFrame.covering([-t, -t, 0.0], [W + t, D + t, z_max], pitch)
        solids = [p for p in layout.parts if p.group != "floor"]
        count, owned = rasterize(frame, solids)
        return cls(layout, frame, count, owned, occupancy_sdf(frame, count > 0), patch_margin, fine_pitch)

    def without_object(self, object_id: str, reach: float = 0.35) -> CompositeSDF:
        """Obstacle SDF of the layout with ``object_id`` removed (a local patch around it)."""
        obj = self.layout.object(object_id)
        lo, hi = obj.world_mesh.bounds
        lo = np.maximum(lo - reach, self.frame.origin)
        hi = np.minimum(hi + reach, self.frame.upper)
        i0 = np.floor((lo - self.frame.origin) / self.frame.pitch).astype(int)
        i1 = np.ceil((hi - self.frame.origin) / self.frame.pitch).astype(int) + 1
        sub = self.count[i0[0]:i1[0], i0[1]:i1[1], i0[2]:i1[2]].astype(np.int16)
        idx = self.object_voxels.get(object_id, np.zeros((0, 3), int)) - i0
        ok = ((idx >= 0) & (idx < np.asarray(sub.shape))).all(1)
        np.subtract.at(sub, tuple(idx[ok].T), 1)
        pframe = GridFrame(self.frame.origin + i0 * self.frame.pitch, sub.shape, self.frame.pitch)
        patch = occupancy_sdf(pframe, sub > 0)
        m = self.patch_margin
        return CompositeSDF(self.sdf, [(patch, pframe.origin + m, pframe.upper - m)])

    def object_sdf(self, object_id: str, margin: float = 0.06) -> SceneSDF:
        """Fine SDF of one object alone (fine_pitch voxels, ``margin`` around its box)."""
        obj = self.layout.object(object_id)
        lo, hi = obj.world_mesh.bounds
        frame = GridFrame.covering(lo - margin, hi + margin, self.fine_pitch)
        count, _ = rasterize(frame, self.layout.object_parts[object_id])
        return occupancy_sdf(frame, count > 0)

    def obstacles(self) -> CompositeSDF:
        return CompositeSDF(self.sdf)
