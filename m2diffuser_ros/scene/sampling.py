"""Seeded fixed-size sampling of the model input: 4096 scene points + 512 task points.

Default method ``voxel_random``: keep one random point per occupied voxel (so dense regions near the
sensor do not dominate), then choose the wanted number of those at random. When a class has fewer
occupied voxels than wanted, the other points of the class fill up; when it has fewer points than
wanted, points repeat. ``fps`` runs open3d's farthest point sampling on a voxel-random candidate set
(better coverage, slower). Every choice comes from one numpy Generator, so a seed reproduces it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from .crop import CroppedCloud
from .labels import LABEL_FOR_TASK_SEGMENT, LABEL_NAMES, LABEL_SCENE, SEGMENT_GOAL, SEGMENT_SCENE, check_task_segment

SAMPLING_METHODS = ("voxel_random", "fps")


@dataclass(frozen=True)
class SamplingConfig:
    """Sizes and method of the model input sampling; voxel sizes in metres."""

    num_scene_points: int = 4096
    num_task_points: int = 512
    method: str = "voxel_random"
    scene_voxel_size: float = 0.04
    task_voxel_size: float = 0.01
    fps_candidates_factor: int = 4

    def __post_init__(self):
        for name in ("num_scene_points", "num_task_points", "fps_candidates_factor"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"SamplingConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.method not in SAMPLING_METHODS:
            raise ValueError(f"SamplingConfig.method must be one of {SAMPLING_METHODS}, got {self.method!r}")
        for name in ("scene_voxel_size", "task_voxel_size"):
            if not float(getattr(self, name)) > 0:
                raise ValueError(f"SamplingConfig.{name} must be > 0, got {getattr(self, name)}")


def voxel_random_indices(points: np.ndarray, voxel_size: float, rng: np.random.Generator) -> np.ndarray:
    """Indices of one uniformly random point per occupied voxel of ``points`` (N, 3), ordered by voxel.

    The voxel key and the rank in a random permutation are packed into one int64 and sorted, which
    is several times faster than ``np.unique(..., return_index=True)`` (a stable argsort).
    """
    n = points.shape[0]
    perm = rng.permutation(n)
    shuffled = points.take(perm, axis=0)
    cells = []  # per-axis 1-D arrays: numpy reduces those much faster than the columns of an (N, 3) array
    for axis in range(3):
        cell = np.floor(shuffled[:, axis] / voxel_size).astype(np.int64)
        cell -= cell.min()
        cells.append(cell)
    dims = [int(c.max()) + 1 for c in cells]
    bits = max(1, (n - 1).bit_length())
    if float(np.prod(dims, dtype=np.float64)) < 2.0 ** (62 - bits):
        key = (cells[0] * dims[1] + cells[1]) * dims[2] + cells[2]
        packed = np.sort((key << bits) | np.arange(n, dtype=np.int64))
        voxel = packed >> bits
        first = np.empty(n, dtype=bool)
        first[0] = True
        np.not_equal(voxel[1:], voxel[:-1], out=first[1:])
        rank = packed[first] & ((1 << bits) - 1)
    else:  # a huge extent at a tiny voxel: fall back to the general (slower) unique
        _, rank = np.unique(np.stack(cells, axis=1), axis=0, return_index=True)
    return perm[rank]


def _fill_to(chosen: np.ndarray, n_points: int, n: int, rng: np.random.Generator) -> np.ndarray:
    """Top ``chosen`` up to n indices with other points (without, then with replacement), shuffled."""
    if chosen.size < n:
        rest = np.setdiff1d(np.arange(n_points), chosen, assume_unique=False)
        take = min(rest.size, n - chosen.size)
        chosen = np.concatenate([chosen, rng.choice(rest, take, replace=False)])
        if chosen.size < n:
            chosen = np.concatenate([chosen, rng.choice(n_points, n - chosen.size, replace=True)])
    return rng.permutation(chosen)


def _farthest_point_indices(points: np.ndarray, n: int, rng: np.random.Generator) -> np.ndarray:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points.astype(np.float64)))
    picked = np.asarray(cloud.farthest_point_down_sample(n, int(rng.integers(points.shape[0]))).points)
    _, index = cKDTree(points).query(picked)  # open3d returns points, not indices
    return index.astype(np.int64)


def sample_indices(points: np.ndarray, n: int, rng: np.random.Generator, voxel_size: float,
                   method: str = "voxel_random", fps_candidates_factor: int = 4) -> np.ndarray:
    """(n,) int64 indices into points (N >= 1, 3), chosen as the module docstring describes."""
    n_points = points.shape[0]
    if n_points == 0:
        raise ValueError("cannot sample from an empty point set")
    representatives = voxel_random_indices(points, voxel_size, rng)
    if method == "fps":
        candidates = representatives
        if candidates.size > fps_candidates_factor * n:
            candidates = rng.choice(candidates, fps_candidates_factor * n, replace=False)
        if candidates.size > n:
            return rng.permutation(candidates[_farthest_point_indices(points[candidates], n, rng)])
        return _fill_to(candidates, n_points, n, rng)
    if representatives.size >= n:
        return rng.choice(representatives, n, replace=False)
    return _fill_to(representatives, n_points, n, rng)


def _check_task_points(task_points: np.ndarray) -> np.ndarray:
    task_points = np.asarray(task_points, dtype=np.float32)
    if task_points.ndim != 2 or task_points.shape[1] != 3 or task_points.shape[0] == 0:
        raise ValueError(f"task_points must be shaped (M >= 1, 3), got {task_points.shape}")
    if not np.isfinite(task_points).all():
        raise ValueError(f"task_points holds {int((~np.isfinite(task_points)).any(axis=1).sum())} non-finite points")
    return task_points


def sample_model_input(cloud: CroppedCloud, task_segment: int, config: SamplingConfig, rng: np.random.Generator,
                       task_points: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Model input from a cropped cloud: points (S + T, 3) float32 and segments (S + T,) int64.

    The first ``num_scene_points`` rows are scene points (label 0), the last ``num_task_points``
    are the task part: base-frame ``task_points`` if given (required for goal reaching: gripper
    points at the goal pose), else the cloud's points of the task's label. An empty class is an
    error naming the class and the crop box.
    """
    task_segment = check_task_segment(task_segment)
    scene = np.compress(cloud.labels == LABEL_SCENE, cloud.points, axis=0)
    if scene.shape[0] == 0:
        raise ValueError(f"no {LABEL_NAMES[LABEL_SCENE]} points (label {LABEL_SCENE}) left inside the "
                         f"{cloud.box.describe()} ({cloud.n_input} input points)")
    if task_points is not None:
        task = _check_task_points(task_points)
    elif task_segment == SEGMENT_GOAL:
        raise ValueError("goal reaching needs task_points: gripper points rendered at the goal pose (base frame)")
    else:
        label = LABEL_FOR_TASK_SEGMENT[task_segment]
        task = np.compress(cloud.labels == label, cloud.points, axis=0)
        if task.shape[0] == 0:
            raise ValueError(f"no {LABEL_NAMES[label]} points (label {label}) left inside the "
                             f"{cloud.box.describe()} ({cloud.n_input} input points)")
    s, t = config.num_scene_points, config.num_task_points
    scene_idx = sample_indices(scene, s, rng, config.scene_voxel_size, config.method, config.fps_candidates_factor)
    task_idx = sample_indices(task, t, rng, config.task_voxel_size, config.method, config.fps_candidates_factor)
    points = np.concatenate([scene.take(scene_idx, axis=0), task.take(task_idx, axis=0)]).astype(np.float32, copy=False)
    segments = np.concatenate([np.full(s, SEGMENT_SCENE, np.int64), np.full(t, task_segment, np.int64)])
    return points, segments
