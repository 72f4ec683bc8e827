"""SceneObservation: the one thing the planner consumes about the scene.

World scan + base pose -> base-frame crop -> seeded model input (4096 scene + 512 task points with
segment ids) + scene SDF of the obstacle labels. Everything is robot-centric: expressed in the base
frame at the start of planning.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..config import load_config
from ..resources import config_dir
from .crop import CropConfig, crop_to_base
from .floor import FloorConfig, FloorMap
from .labels import (
    LABEL_OBJECT,
    NUM_SEGMENTS,
    SEGMENT_NAMES,
    SEGMENT_OBJECT,
    check_labels,
    check_task_segment,
    class_counts,
)
from .pointcloud import DecodedCloud, decode_pointcloud2
from .pose import PlanarPose, planar_pose_from_message
from .sampling import SamplingConfig, sample_model_input
from .sdf import PatchedSDF, SceneSDF, SDFConfig


@dataclass(frozen=True)
class SceneConfig:
    """Settings of the whole observation pipeline (``scene:`` section of config/scene.yaml)."""

    crop: CropConfig = field(default_factory=CropConfig)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    sdf: SDFConfig = field(default_factory=SDFConfig)
    floor: FloorConfig = field(default_factory=FloorConfig)
    label_field: str = "label"
    max_tilt_deg: float = 5.0

    def __post_init__(self):
        for name, cls in (("crop", CropConfig), ("sampling", SamplingConfig), ("sdf", SDFConfig), ("floor", FloorConfig)):
            if not isinstance(getattr(self, name), cls):
                raise ValueError(f"SceneConfig.{name} must be a {cls.__name__}, got {type(getattr(self, name)).__name__}")
        if not self.label_field:
            raise ValueError("SceneConfig.label_field must be a non-empty field name")
        if not 0 <= self.max_tilt_deg <= 90:
            raise ValueError(f"SceneConfig.max_tilt_deg must be in [0, 90], got {self.max_tilt_deg}")


def load_scene_config(path: str | Path | None = None) -> SceneConfig:
    """SceneConfig from ``path`` (default: config/scene.yaml), section ``scene``."""
    return load_config(SceneConfig, path or config_dir() / "scene.yaml", "scene")


def model_input_features(points, segments):
    """xyz + one-hot segment: points (..., P, 3), segments (..., P) -> (..., P, 3 + NUM_SEGMENTS).

    torch tensors give a tensor in the points' dtype; numpy arrays give float32 numpy.
    """
    if isinstance(points, torch.Tensor):
        segments = torch.as_tensor(segments, device=points.device)
        if segments.shape != points.shape[:-1] or points.shape[-1] != 3:
            raise ValueError(f"points (..., P, 3) and segments (..., P) disagree: {tuple(points.shape)}, {tuple(segments.shape)}")
        if segments.numel() and (segments.min() < 0 or segments.max() >= NUM_SEGMENTS):
            raise ValueError(f"segments must be in [0, {NUM_SEGMENTS}), got [{int(segments.min())}, {int(segments.max())}]")
        one_hot = torch.nn.functional.one_hot(segments.long(), NUM_SEGMENTS).to(points.dtype)
        return torch.cat([points, one_hot], dim=-1)
    points, segments = np.asarray(points, np.float32), np.asarray(segments)
    if segments.shape != points.shape[:-1] or points.shape[-1] != 3:
        raise ValueError(f"points (..., P, 3) and segments (..., P) disagree: {points.shape}, {segments.shape}")
    if segments.size and (segments.min() < 0 or segments.max() >= NUM_SEGMENTS):
        raise ValueError(f"segments must be in [0, {NUM_SEGMENTS}), got [{segments.min()}, {segments.max()}]")
    return np.concatenate([points, np.eye(NUM_SEGMENTS, dtype=np.float32)[segments]], axis=-1)


@dataclass(frozen=True)
class SceneObservation:
    """What the planner sees, robot-centric (base frame at the planning start).

    points (M, 3) float32 / labels (M,) int64: the cropped scan. model_points (S + T, 3) float32 and
    model_segments (S + T,) int64: the network input, first S = 4096 scene, last T = 512 task points.
    sdf: SceneSDF of the task's obstacle labels over the crop box. base_pose: world <- base.
    contact_sdf: grasping only, the obstacles without the target object in a box around it (see
    ``SDFConfig.contact_padding``; ``contact_field()`` patches it into ``sdf``), else None.
    floor: FloorMap of the same obstacles up to the arm mount, projected onto the floor (None: not built).
    """

    points: np.ndarray
    labels: np.ndarray
    model_points: np.ndarray
    model_segments: np.ndarray
    task_segment: int
    sdf: SceneSDF
    base_pose: PlanarPose
    world_frame_id: str
    base_frame_id: str
    stamp_ns: int
    crop_box: CropConfig
    obstacle_labels: tuple[int, ...]
    n_input_points: int
    timings_ms: dict[str, float] = field(default_factory=dict)
    contact_sdf: SceneSDF | None = None
    floor: FloorMap | None = None

    def contact_field(self) -> PatchedSDF | None:
        """The field for the waypoint allowed to touch the target (``query`` like a SceneSDF), or None."""
        return None if self.contact_sdf is None else PatchedSDF(self.sdf, self.contact_sdf)

    def model_features(self, device: Any = None, dtype: torch.dtype = torch.float32) -> torch.Tensor:
        """(S + T, 3 + NUM_SEGMENTS) network input features as a tensor."""
        points = torch.as_tensor(self.model_points, dtype=dtype, device=device)
        return model_input_features(points, torch.as_tensor(self.model_segments, device=device))

    def class_counts(self) -> dict[str, int]:
        """Cropped points per class name."""
        return class_counts(self.labels, self.points.shape[0])

    def summary(self) -> str:
        counts = ", ".join(f"{k} {v}" for k, v in self.class_counts().items())
        return (f"{self.points.shape[0]} of {self.n_input_points} points in the {self.crop_box.describe()} ({counts}); "
                f"model input {self.model_points.shape[0]} points with task segment "
                f"{self.task_segment} ({SEGMENT_NAMES[self.task_segment]}); sdf {self.sdf.shape} at "
                f"{self.sdf.voxel_size * 100:g} cm")


def build_observation(points_world: np.ndarray, labels: np.ndarray | None, pose: PlanarPose, task_segment: int,
                      config: SceneConfig | None = None, seed: int = 0, task_points: np.ndarray | None = None, *,
                      cloud_frame_id: str, stamp_ns: int | None = None) -> SceneObservation:
    """Build the observation from world points (N, 3) and labels (N,) (None: all scene).

    cloud_frame_id must equal ``pose.frame_id``. task_points: base-frame task points (M, 3),
    required for goal reaching (gripper points at the goal pose), optional otherwise (they replace
    the labelled task points). seed makes the sampling reproducible. stamp_ns defaults to the pose's.
    """
    config = config or SceneConfig()
    task_segment = check_task_segment(task_segment)
    if labels is not None:
        labels = np.asarray(labels)
        if labels.dtype.kind not in "iu":
            raise ValueError(f"labels must be integers, got {labels.dtype}")
        check_labels(labels)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    cropped = crop_to_base(points_world, labels, pose, cloud_frame_id, config.crop)
    timings["crop_ms"] = (time.perf_counter() - start) * 1e3
    start = time.perf_counter()
    rng = np.random.default_rng(seed)
    model_points, model_segments = sample_model_input(cropped, task_segment, config.sampling, rng, task_points)
    timings["sample_ms"] = (time.perf_counter() - start) * 1e3
    obstacle_labels = config.sdf.obstacle_labels(task_segment)
    obstacles = np.compress(np.isin(cropped.labels, obstacle_labels), cropped.points, axis=0)
    sdf = SceneSDF.from_points(obstacles, config.sdf, box=config.crop)
    timings["sdf_ms"] = sdf.build_ms
    floor = None
    if config.floor.enabled:
        floor = FloorMap.from_points(obstacles, config.crop.lower, config.crop.upper, config.floor)
        timings["floor_ms"] = floor.build_ms
    contact_sdf = None
    if task_segment == SEGMENT_OBJECT:
        contact_sdf = _contact_sdf(cropped.points, cropped.labels, obstacle_labels, config)
        timings["contact_sdf_ms"] = contact_sdf.build_ms if contact_sdf is not None else 0.0
    return SceneObservation(points=cropped.points, labels=cropped.labels, model_points=model_points,
                            model_segments=model_segments, task_segment=task_segment, sdf=sdf, base_pose=pose,
                            world_frame_id=pose.frame_id, base_frame_id=pose.child_frame_id,
                            stamp_ns=pose.stamp_ns if stamp_ns is None else int(stamp_ns), crop_box=config.crop,
                            obstacle_labels=obstacle_labels, n_input_points=cropped.n_input, timings_ms=timings,
                            contact_sdf=contact_sdf, floor=floor)


def _contact_sdf(points: np.ndarray, labels: np.ndarray, obstacle_labels: tuple[int, ...],
                 config: SceneConfig) -> SceneSDF | None:
    """SDF of the obstacles without the target object, in the target's box grown by contact_padding
    (down to the crop floor, so the floor closure means the same); None without target points."""
    target = np.compress(labels == LABEL_OBJECT, points, axis=0)
    if target.shape[0] == 0:
        return None
    pad, crop = config.sdf.contact_padding, config.crop
    lower = np.maximum(target.min(axis=0) - pad, crop.lower)
    upper = np.minimum(target.max(axis=0) + pad, crop.upper)
    lower[2] = crop.lower[2]
    keep = np.isin(labels, [label for label in obstacle_labels if label != LABEL_OBJECT])
    return SceneSDF.from_points(np.compress(keep, points, axis=0), config.sdf, box=(lower, upper))


def build_observation_from_cloud(cloud: DecodedCloud, pose: PlanarPose, task_segment: int,
                                 config: SceneConfig | None = None, seed: int = 0,
                                 task_points: np.ndarray | None = None) -> SceneObservation:
    """build_observation for a decoded cloud (its frame id is checked, its stamp is the observation's)."""
    return build_observation(cloud.points, cloud.labels, pose, task_segment, config, seed, task_points,
                             cloud_frame_id=cloud.frame_id, stamp_ns=cloud.stamp_ns)


def observation_from_messages(cloud_msg: Any, pose_msg: Any, task_segment: int, config: SceneConfig | None = None,
                              seed: int = 0, task_points: np.ndarray | None = None) -> SceneObservation:
    """PointCloud2 + Odometry/PoseStamped/TransformStamped (any library) -> SceneObservation."""
    config = config or SceneConfig()
    start = time.perf_counter()
    cloud = decode_pointcloud2(cloud_msg, config.label_field)
    decode_ms = (time.perf_counter() - start) * 1e3
    pose = planar_pose_from_message(pose_msg, config.max_tilt_deg)
    observation = build_observation_from_cloud(cloud, pose, task_segment, config, seed, task_points)
    observation.timings_ms["decode_ms"] = decode_ms
    return observation
