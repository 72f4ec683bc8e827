"""World points -> base frame at the planning start -> robot-centric box.

The default box is the paper's 6 x 6 x 2 m box around the robot; its z minimum (2 cm above the
floor) drops the floor points, which would otherwise dominate the sampled model input.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .labels import LABEL_SCENE
from .pose import PlanarPose


@dataclass(frozen=True)
class CropConfig:
    """Axis-aligned box in the base frame: (min, max) per axis in metres."""

    x_range: tuple[float, float] = (-3.0, 3.0)
    y_range: tuple[float, float] = (-3.0, 3.0)
    z_range: tuple[float, float] = (0.02, 2.0)

    def __post_init__(self):
        for name in ("x_range", "y_range", "z_range"):
            value = tuple(float(v) for v in getattr(self, name))
            if len(value) != 2 or not np.isfinite(value).all() or not value[0] < value[1]:
                raise ValueError(f"CropConfig.{name} must be finite (min, max) with min < max, got {getattr(self, name)}")
            object.__setattr__(self, name, value)

    @property
    def lower(self) -> np.ndarray:
        """(3,) float64 box minimum."""
        return np.array([self.x_range[0], self.y_range[0], self.z_range[0]])

    @property
    def upper(self) -> np.ndarray:
        """(3,) float64 box maximum."""
        return np.array([self.x_range[1], self.y_range[1], self.z_range[1]])

    def describe(self) -> str:
        return (f"crop box x [{self.x_range[0]:g}, {self.x_range[1]:g}] y [{self.y_range[0]:g}, {self.y_range[1]:g}] "
                f"z [{self.z_range[0]:g}, {self.z_range[1]:g}] m (base frame)")


@dataclass(frozen=True)
class CroppedCloud:
    """Points (M, 3) float32 and labels (M,) int64 in the base frame, inside ``box``."""

    points: np.ndarray
    labels: np.ndarray
    n_input: int
    box: CropConfig


def check_cloud_frame(cloud_frame_id: str, pose: PlanarPose) -> None:
    """The cloud must be expressed in the pose's parent frame; refuse with both names otherwise."""
    if cloud_frame_id != pose.frame_id:
        raise ValueError(f"cloud frame {cloud_frame_id!r} is not the base pose's parent frame {pose.frame_id!r}; "
                         f"transform the cloud into {pose.frame_id!r} first")


def inside_box(points: np.ndarray, box: CropConfig) -> np.ndarray:
    """(N,) bool: points (N, 3) inside the closed box."""
    lo, hi = box.lower, box.upper
    keep = (points[:, 0] >= lo[0]) & (points[:, 0] <= hi[0])  # per column: much faster than .all(axis=1)
    for axis in (1, 2):
        keep &= (points[:, axis] >= lo[axis]) & (points[:, axis] <= hi[axis])
    return keep


def crop_to_base(points_world: np.ndarray, labels: np.ndarray | None, pose: PlanarPose, cloud_frame_id: str,
                 box: CropConfig) -> CroppedCloud:
    """Transform world points (N, 3) into ``pose``'s base frame and keep those inside ``box``.

    labels: (N,) ints or None (then every point is scene). Raises ValueError if the cloud's frame is
    not the pose's parent frame or the shapes disagree.
    """
    check_cloud_frame(cloud_frame_id, pose)
    points_world = np.asarray(points_world)
    if points_world.ndim != 2 or points_world.shape[1] != 3:
        raise ValueError(f"points_world must be shaped (N, 3), got {points_world.shape}")
    n = points_world.shape[0]
    if labels is None:
        labels = np.full(n, LABEL_SCENE, dtype=np.int64)
    labels = np.asarray(labels)
    if labels.shape != (n,):
        raise ValueError(f"labels must be shaped ({n},) like points_world, got {labels.shape}")
    points_base = pose.world_to_base(points_world)
    keep = inside_box(points_base, box)
    return CroppedCloud(points=np.compress(keep, points_base, axis=0),
                        labels=np.compress(keep, labels).astype(np.int64, copy=False), n_input=n, box=box)
