"""Task definitions shared by the data, planner and ROS layers.

Every pose and point here is robot-centric: expressed in the robot's base frame at the start of
planning (so q0 has base joints (0, 0, 0)). Arrays are numpy float64/float32; tasks are frozen and
validated on construction so a malformed task never reaches the planner.

- GoalTask: reach one tool (TCP) pose; the model sees gripper points rendered at that pose.
- GraspTask: grasp one object; candidate TCP poses (K, 4, 4) come from its geometry.
- PlaceTask: put the held object (in-hand transform known) onto a target area on a support.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from functools import cached_property

import numpy as np


class TaskType(IntEnum):
    """Task ids used in datasets and the model (the ``task`` field of a sample)."""

    GOAL = 0
    GRASP = 1
    PLACE = 2


def _check_poses(name: str, T: np.ndarray, single: bool) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    want = (4, 4) if single else (None, 4, 4)
    if T.ndim != len(want) or T.shape[-2:] != (4, 4) or (not single and T.shape[0] < 1):
        raise ValueError(f"{name} must be shaped {'(4, 4)' if single else '(K>=1, 4, 4)'}, got {T.shape}")
    if not np.isfinite(T).all():
        raise ValueError(f"{name} contains NaN or Inf")
    R = T[..., :3, :3]
    err = np.abs(R @ np.swapaxes(R, -1, -2) - np.eye(3)).max()
    if err > 1e-4 or np.abs(T[..., 3, :] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError(f"{name} is not a rigid transform (orthonormality error {err:.2e})")
    return T


def _check_points(name: str, p: np.ndarray, min_count: int = 1) -> np.ndarray:
    p = np.asarray(p, dtype=np.float32)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < min_count:
        raise ValueError(f"{name} must be shaped (N>={min_count}, 3), got {p.shape}")
    if not np.isfinite(p).all():
        raise ValueError(f"{name} contains NaN or Inf")
    return p


@dataclass(frozen=True)
class TargetBox:
    """An upright box in the base frame: centre (3,), full size (3,), yaw about z (rad)."""

    center: np.ndarray
    size: np.ndarray
    yaw: float = 0.0

    def __post_init__(self):
        c = np.asarray(self.center, dtype=np.float64)
        s = np.asarray(self.size, dtype=np.float64)
        if c.shape != (3,) or s.shape != (3,) or not (np.isfinite(c).all() and np.isfinite(s).all()):
            raise ValueError(f"TargetBox centre and size must be finite (3,), got {c.shape}, {s.shape}")
        if (s < 0).any():
            raise ValueError(f"TargetBox size must be non-negative, got {s}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)
        object.__setattr__(self, "yaw", float(self.yaw))

    def corners_xy(self) -> np.ndarray:
        """(4, 2) footprint corners, counter-clockwise."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        half = self.size[:2] / 2
        local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
        return local @ np.array([[c, s], [-s, c]]) + self.center[:2]


@dataclass(frozen=True)
class GoalTask:
    """Reach ``goal_pose`` (4, 4), the TCP pose in the base frame."""

    goal_pose: np.ndarray
    type: TaskType = field(default=TaskType.GOAL, init=False)

    def __post_init__(self):
        object.__setattr__(self, "goal_pose", _check_poses("goal_pose", self.goal_pose, single=True))


@dataclass(frozen=True)
class GraspTask:
    """Grasp object ``object_id``.

    object_points: (N, 3) base-frame surface points of the object. grasp_poses: (K, 4, 4) candidate
    TCP poses in the base frame (approach +z, fingers along y, gripper open 0.085 m).
    """

    object_id: str
    object_points: np.ndarray
    grasp_poses: np.ndarray
    type: TaskType = field(default=TaskType.GRASP, init=False)

    def __post_init__(self):
        if not self.object_id:
            raise ValueError("object_id must be a non-empty string")
        object.__setattr__(self, "object_points", _check_points("object_points", self.object_points))
        object.__setattr__(self, "grasp_poses", _check_poses("grasp_poses", self.grasp_poses, single=False))


@dataclass(frozen=True)
class PlaceTask:
    """Place the held object on ``target_box``.

    object_from_tcp: (4, 4) pose of the TCP in the object frame (object <- TCP), so that
    T_base_object = T_base_tcp @ inv(object_from_tcp). object_points: (N, 3) object surface points
    in the object frame (its stable placement face is z = 0, the object's lowest point).
    object_extents: (3,) the object's bounding box size. target_points: (M, 3) base-frame points of
    the target area (the support surface inside the box). target_box: the area the object's box
    must overlap (horizontal overlap ratio >= 0.5 for success).
    """

    object_id: str
    object_from_tcp: np.ndarray
    object_points: np.ndarray
    object_extents: np.ndarray
    target_points: np.ndarray
    target_box: TargetBox
    type: TaskType = field(default=TaskType.PLACE, init=False)

    @cached_property
    def tcp_from_object(self) -> np.ndarray:
        """(4, 4) pose of the object in the TCP frame, inv(object_from_tcp) (computed once, read-only)."""
        inverse = np.linalg.inv(self.object_from_tcp)
        inverse.setflags(write=False)
        return inverse

    def points_in_tcp(self, count: int) -> np.ndarray:
        """(M, 3) held-object points (every k-th of object_points, M <= count) in the TCP frame."""
        pts = self.object_points[:: max(1, len(self.object_points) // count)][:count].astype(np.float64)
        return pts @ self.tcp_from_object[:3, :3].T + self.tcp_from_object[:3, 3]

    def __post_init__(self):
        if not self.object_id:
            raise ValueError("object_id must be a non-empty string")
        object.__setattr__(self, "object_from_tcp", _check_poses("object_from_tcp", self.object_from_tcp, single=True))
        object.__setattr__(self, "object_points", _check_points("object_points", self.object_points))
        ext = np.asarray(self.object_extents, dtype=np.float64)
        if ext.shape != (3,) or (ext <= 0).any():
            raise ValueError(f"object_extents must be positive (3,), got {ext}")
        object.__setattr__(self, "object_extents", ext)
        object.__setattr__(self, "target_points", _check_points("target_points", self.target_points))
        if not isinstance(self.target_box, TargetBox):
            raise ValueError(f"target_box must be a TargetBox, got {type(self.target_box).__name__}")

    def object_pose(self, tcp_pose: np.ndarray) -> np.ndarray:
        """Base-frame object pose (..., 4, 4) for TCP poses (..., 4, 4)."""
        return np.asarray(tcp_pose) @ self.tcp_from_object


Task = GoalTask | GraspTask | PlaceTask

__all__ = ["GoalTask", "GraspTask", "PlaceTask", "TargetBox", "Task", "TaskType"]
