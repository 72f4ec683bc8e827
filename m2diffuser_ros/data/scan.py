"""Simulated robot-centric "perfect 3D scan": labelled surface points of a layout, world frame.

Points are sampled uniformly on every surface within ``radius`` of the robot (trimesh area-weighted
sampling) at ``points_per_m2``; the target object and the placement area get at least
``min_task_points`` each. Labels follow scene/labels.py: 0 scene, 1 target object, 2 placement area
(the support surface inside the target box). Optional Gaussian range noise. ``to_pointcloud2``
exports through the scene package's codec, so the same bytes go into a message or a bag.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from ..scene.crop import crop_to_base
from ..scene.labels import LABEL_OBJECT, LABEL_PLACEMENT, LABEL_SCENE
from ..scene.pointcloud import encode_pointcloud2
from ..scene.pose import PlanarPose
from ..scene.sampling import SamplingConfig, sample_model_input
from ..tasks import TargetBox
from .config import ScanConfig
from .layouts import Layout


def simulate_scan(layout: Layout, start: np.ndarray, config: ScanConfig, seed: int,
                  target_object: str | None = None, target_box: TargetBox | None = None) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) float32 and labels (N,) uint32 around base pose ``start`` (x, y, yaw).

    target_box: world-frame box on a support; the support surface inside it is labelled 2.
    """
    rng = np.random.default_rng([int(seed), 5])
    centre = np.asarray(start[:2], float)
    pts, labs = [], []
    obj_parts = [p for p in layout.parts if p.owner == target_object]
    obj_area = sum(p.surface.area for p in obj_parts)
    for part in layout.parts:
        if part.group == "floor" and not config.include_floor:
            continue
        surface = part.surface  # trimesh's area-weighted sampling, the per-face arrays kept with the part
        lo, hi = surface.bounds
        gap = np.maximum(np.maximum(lo[:2] - centre, centre - hi[:2]), 0.0)
        if np.linalg.norm(gap) > config.radius:
            continue
        is_target = part.owner == target_object
        n = surface.area * config.points_per_m2
        if is_target:
            n = max(n, config.min_task_points * surface.area / max(obj_area, 1e-9))
        n = int(np.ceil(n))
        if n == 0:
            continue
        p = surface.sample(n, int(rng.integers(2**31)))
        pts.append(p)
        labs.append(np.full(n, LABEL_OBJECT if is_target else LABEL_SCENE, np.uint32))
    points = np.concatenate(pts)
    labels = np.concatenate(labs)
    if target_box is not None:
        # the support surface inside the box: drop the scene points there, sample it densely as label 2
        inside = _in_box_xy(points[:, :2], target_box) & (np.abs(points[:, 2] - target_box.center[2]) < 2e-3)
        points, labels = points[~inside], labels[~inside]
        area = float(target_box.size[0] * target_box.size[1])
        n = int(max(np.ceil(area * config.points_per_m2), config.min_task_points))
        uv = rng.uniform(-0.5, 0.5, (n, 2)) * target_box.size[:2]
        c, s = np.cos(target_box.yaw), np.sin(target_box.yaw)
        xy = uv @ np.array([[c, s], [-s, c]]) + target_box.center[:2]
        area_pts = np.column_stack([xy, np.full(n, target_box.center[2])])
        points = np.concatenate([points, area_pts])
        labels = np.concatenate([labels, np.full(n, LABEL_PLACEMENT, np.uint32)])
    if config.noise_std > 0:
        points = points + rng.normal(0.0, config.noise_std, points.shape)
    return points.astype(np.float32), labels


def _in_box_xy(xy: np.ndarray, box: TargetBox) -> np.ndarray:
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    d = xy - box.center[:2]
    u, v = c * d[:, 0] + s * d[:, 1], -s * d[:, 0] + c * d[:, 1]
    return (np.abs(u) <= box.size[0] / 2) & (np.abs(v) <= box.size[1] / 2)


def to_pointcloud2(points: np.ndarray, labels: np.ndarray, frame_id: str = "world", stamp_ns: int = 0):
    """The scan as PointCloud2 fields (scene/pointcloud.py's PointCloud2Data)."""
    return encode_pointcloud2(points, labels, frame_id, stamp_ns)


def model_input(points_world: np.ndarray, labels: np.ndarray, start: np.ndarray, task_segment: int, seed: int,
                task_points: np.ndarray | None = None, sampling: SamplingConfig | None = None,
                crop=None) -> tuple[np.ndarray, np.ndarray]:
    """Robot-centric model input through the scene package's crop and sampler (config/scene.yaml,
    the same the planner node uses): points (4608, 3) float32 and segments (4608,) int64 (first 4096
    scene, last 512 task)."""
    scene = _scene_config()
    pose = PlanarPose(float(start[0]), float(start[1]), float(start[2]))
    cropped = crop_to_base(points_world, labels.astype(np.int64), pose, pose.frame_id, crop or scene.crop)
    return sample_model_input(cropped, task_segment, sampling or scene.sampling, np.random.default_rng(seed), task_points)


@lru_cache(maxsize=1)
def _scene_config():
    from ..scene.observation import load_scene_config

    return load_scene_config()


__all__ = ["simulate_scan", "to_pointcloud2", "model_input", "LABEL_SCENE"]
