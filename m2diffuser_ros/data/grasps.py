"""Antipodal grasp candidates for the parallel gripper, from an object's geometry.

Contacts: surface points whose inward ray leaves the object through a face with an opposite normal
(both within the friction cone) and a width the open gripper spans, on the mesh (rims and walls of
thin shells, handles) and on its convex hull (whole-body grasps of cups and bowls). Each contact pair yields a top
grasp (approach as close to straight down as the finger axis allows) and two side grasps
(horizontal approaches), at two depths, each in both finger orders (the gripper is symmetric but
the arm is not). Candidates are TCP poses in the object's canonical frame (approach +z, fingers
along y) that the open gripper takes without touching the object or its support plane.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import open3d as o3d
import torch
import trimesh

from ..robot.model import GRIPPER_MAX_OPENING, RobotModel
from .layouts import Part
from .objects import ObjectSpec, make_object
from .voxels import GridFrame, occupancy_sdf, rasterize

FINGER_LENGTH = 0.05


class ObjectSDF:
    """Fine SDF of one object in its canonical frame; ``query`` takes points in that frame."""

    def __init__(self, spec: ObjectSpec, pitch: float = 0.005, margin: float = 0.06):
        lo, hi = spec.mesh.bounds
        frame = GridFrame.covering(lo - margin, hi + margin, pitch)
        count, _ = rasterize(frame, [Part("o", "object", m) for m in spec.parts])
        self.sdf = occupancy_sdf(frame, count > 0)
        values = self.sdf.values
        faces = [values[0], values[-1], values[:, 0], values[:, -1], values[:, :, 0], values[:, :, -1]]
        self.boundary_min = float(min(f.min() for f in faces))  # about the margin: no point of the object nearby

    def query(self, points: torch.Tensor) -> torch.Tensor:
        return self.sdf.query(points)

    def query_world(self, points: torch.Tensor, pose: np.ndarray) -> torch.Tensor:
        """Distances for world points (..., 3) with the object at world ``pose`` (4, 4).

        Exact inside the grid's box (the object + ``margin``); beyond it the lower bound
        ``boundary_min`` + distance to the box, so only the few points near the object are interpolated.
        """
        inv = torch.as_tensor(np.linalg.inv(pose), dtype=points.dtype)
        return self.query_local(points @ inv[:3, :3].T + inv[:3, 3])

    def query_local(self, local: torch.Tensor) -> torch.Tensor:
        """``query_world`` for points (..., 3) already in the object's frame."""
        lo, hi = self.sdf.lower.to(local.dtype), self.sdf.upper.to(local.dtype)
        distance = torch.linalg.vector_norm(local - torch.maximum(torch.minimum(local, hi), lo), dim=-1) + self.boundary_min
        near = ((local >= lo) & (local <= hi)).all(-1).nonzero(as_tuple=True)
        if near[0].numel() == 0:
            return distance
        return distance.index_put(near, self.sdf.query(local[near]))


class PlacedObjectSDF:
    """An ObjectSDF at a world pose: ``__call__(world points (..., 3)) -> distances (...)``, the
    inverse pose computed once (a grasp problem's target, queried at every optimisation step)."""

    def __init__(self, sdf: ObjectSDF, pose: np.ndarray):
        self.sdf, self.pose = sdf, np.asarray(pose, dtype=np.float64)
        self.object_from_world = torch.as_tensor(np.linalg.inv(self.pose), dtype=torch.float32)  # (4, 4)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        inv = self.object_from_world.to(points.dtype)
        return self.sdf.query_local(points @ inv[:3, :3].T + inv[:3, 3])


@lru_cache(maxsize=256)
def object_sdf(category: str, seed: int) -> ObjectSDF:
    return ObjectSDF(make_object(category, seed))


def _frames(c: np.ndarray, y: np.ndarray, z: np.ndarray, depth: float) -> np.ndarray:
    x = np.cross(y, z)
    T = np.zeros((len(c), 4, 4))
    T[:, :3, 0], T[:, :3, 1], T[:, :3, 2] = x, y, z
    T[:, :3, 3] = c + depth * z
    T[:, 3, 3] = 1.0
    return T


def antipodal_pairs(mesh: trimesh.Trimesh, count: int, rng: np.random.Generator, max_width: float,
                    cone_deg: float = 20.0) -> tuple[np.ndarray, np.ndarray]:
    """Contact centres (P, 3) and unit finger axes (P, 3) of antipodal pairs on a mesh."""
    pts, face = mesh.sample(count, return_index=True, seed=int(rng.integers(2**31)))
    n = mesh.face_normals[face]
    origins = pts - n * 1e-4
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(mesh.vertices.astype(np.float32)), o3d.core.Tensor(mesh.faces.astype(np.uint32)))
    rays = o3d.core.Tensor(np.hstack([origins, -n]).astype(np.float32))
    hit = scene.cast_rays(rays)
    t_hit, tri = hit["t_hit"].numpy(), hit["primitive_ids"].numpy()
    ray_idx = np.flatnonzero(np.isfinite(t_hit))
    if len(ray_idx) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3))
    loc = origins[ray_idx] - n[ray_idx] * t_hit[ray_idx, None]
    p1, n1 = pts[ray_idx], n[ray_idx]
    n2 = mesh.face_normals[tri[ray_idx]]
    d = loc - p1
    w = np.linalg.norm(d, axis=1)
    cos = np.cos(np.radians(cone_deg))
    with np.errstate(invalid="ignore", divide="ignore"):
        axis = d / w[:, None]
    ok = (w > 0.003) & (w < max_width) & ((n1 * n2).sum(1) < -cos) & ((axis * -n1).sum(1) > cos)
    return (p1[ok] + loc[ok]) / 2, axis[ok]


def grasp_candidates_local(robot: RobotModel, spec: ObjectSpec, sdf: ObjectSDF, rng: np.random.Generator,
                           samples: int = 400, max_width: float = 0.075, clearance: float = 0.003,
                           support_clearance: float = 0.012, depths=(0.006, 0.015, 0.03),
                           max_checked: int = 600) -> np.ndarray:
    """(K, 4, 4) collision-free TCP poses in the object frame (possibly K = 0)."""
    pairs = [antipodal_pairs(m, samples, rng, max_width) for m in (spec.mesh, spec.mesh.convex_hull)]
    c, y = np.concatenate([p[0] for p in pairs]), np.concatenate([p[1] for p in pairs])
    if len(c) == 0:
        return np.zeros((0, 4, 4))
    down = np.array([0.0, 0.0, -1.0])
    top = down - (y @ down)[:, None] * y
    top_ok = np.linalg.norm(top, axis=1) > 0.7
    top = top / np.maximum(np.linalg.norm(top, axis=1, keepdims=True), 1e-9)
    side = np.cross(y, [0.0, 0.0, 1.0])
    side_ok = np.linalg.norm(side, axis=1) > 0.7
    side = side / np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    poses = []
    for depth in depths:
        for z, ok in ((top, top_ok), (side, side_ok), (-side, side_ok)):
            for sgn in (1.0, -1.0):
                if ok.any():
                    poses.append(_frames(c[ok], sgn * y[ok], z[ok], depth))
    if not poses:
        return np.zeros((0, 4, 4))
    T = np.concatenate(poses)
    if len(T) > max_checked:  # a random subset is plenty and keeps the SDF check cheap
        T = T[rng.permutation(len(T))[:max_checked]]
    Tt = torch.as_tensor(T, dtype=torch.float32)
    g = robot.gripper_points_at_pose(Tt, 256, GRIPPER_MAX_OPENING)
    free = (sdf.query(g).amin(-1) > clearance) & (g[..., 2].amin(-1) > support_clearance)
    return T[free.numpy()]


@lru_cache(maxsize=256)
def _cached_candidates(category: str, seed: int) -> np.ndarray:
    robot = _robot()
    spec = make_object(category, seed)
    return grasp_candidates_local(robot, spec, object_sdf(category, seed), np.random.default_rng([seed, 11]))


@lru_cache(maxsize=1)
def _robot():
    return RobotModel()


def grasp_candidates(spec: ObjectSpec) -> np.ndarray:
    """Cached (K, 4, 4) object-frame grasp candidates of an object instance."""
    return _cached_candidates(spec.category, spec.seed)
