"""Task targets from what the node sees: grasp candidates and placement areas from the labelled
scan, the in-hand transform of a grasped object, goal poses from PoseStamped-shaped messages.

Pure numpy (no rclpy): the node calls these with base-frame points of a SceneObservation. Any
failure is a TargetError whose message is the one-line reason the service returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..tasks import TargetBox
from .params import param


class TargetError(ValueError):
    """No usable target in the input; the message says precisely why."""


@dataclass(frozen=True)
class GraspTargetConfig:
    """How grasp candidates are made from an object's scanned points (parallel-jaw, top and side)."""

    max_width_m: float = param(0.075, "widest object footprint side the open gripper (0.085 m) grasps, with margin (m)")
    top_depth_m: float = param(0.03, "how far below the object's top the TCP sits in a top grasp (m)")
    side_min_height_m: float = param(0.03, "lowest TCP height above the object's bottom in a side grasp (m)")
    min_points: int = param(20, "fewer object points than this in the crop box is an error")

    def __post_init__(self):
        if not 0 < self.max_width_m <= 0.085:
            raise ValueError(f"max_width_m must be in (0, 0.085], got {self.max_width_m}")
        if self.top_depth_m < 0 or self.side_min_height_m < 0 or self.min_points < 1:
            raise ValueError(f"invalid GraspTargetConfig {self}")


def quaternion_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """(3, 3) rotation of a quaternion (normalised here; raises for a zero or non-finite one)."""
    q = np.array([w, x, y, z], dtype=np.float64)
    n = np.linalg.norm(q)
    if not np.isfinite(n) or n < 1e-9:
        raise TargetError(f"invalid quaternion (w={w}, x={x}, y={y}, z={z})")
    w, x, y, z = q / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                     [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                     [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def matrix_quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation matrix (Shepperd's method)."""
    R = np.asarray(R, dtype=np.float64)
    t = np.trace(R)
    if t > 0:
        s = 2.0 * math.sqrt(t + 1.0)
        return 0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * math.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
    q = np.empty(4)
    q[0] = (R[k, j] - R[j, k]) / s
    q[1 + i] = 0.25 * s
    q[1 + j] = (R[j, i] + R[i, j]) / s
    q[1 + k] = (R[k, i] + R[i, k]) / s
    return tuple(float(v) for v in q)


def pose_matrix(pose) -> np.ndarray:
    """(4, 4) of a geometry_msgs/Pose-shaped object (position, orientation)."""
    T = np.eye(4)
    o, p = pose.orientation, pose.position
    T[:3, :3] = quaternion_matrix(o.w, o.x, o.y, o.z)
    T[:3, 3] = [p.x, p.y, p.z]
    if not np.isfinite(T).all():
        raise TargetError("pose position is not finite")
    return T


def planar_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    """(4, 4) world <- base of a planar pose."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -s, 0, x], [s, c, 0, y], [0, 0, 1, 0], [0, 0, 0, 1.0]])


def goal_in_base(goal_msg, base_pose, world_frame: str, base_frame: str) -> np.ndarray:
    """A PoseStamped goal as a TCP pose (4, 4) in the base frame at the planning start.

    The goal may be given in the world frame (composed with the base pose) or in the base frame.
    """
    frame = str(goal_msg.header.frame_id)
    T = pose_matrix(goal_msg.pose)
    if frame == base_frame:
        return T
    if frame == world_frame:
        return np.linalg.inv(planar_matrix(base_pose.x, base_pose.y, base_pose.yaw)) @ T
    raise TargetError(f"frames disagree: goal pose frame {frame!r} is neither the world frame {world_frame!r} "
                      f"nor the base frame {base_frame!r}")


@dataclass(frozen=True)
class Footprint:
    """An upright box fitted to points: centre (3,), yaw of its first axis, size (3,)."""

    center: np.ndarray
    yaw: float
    size: np.ndarray

    @property
    def axes(self) -> np.ndarray:
        """(2, 3) horizontal unit axes (along size[0], along size[1])."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return np.array([[c, s, 0.0], [-s, c, 0.0]])

    @property
    def bottom(self) -> float:
        return float(self.center[2] - self.size[2] / 2)

    @property
    def top(self) -> float:
        return float(self.center[2] + self.size[2] / 2)


def _min_area_yaw(xy: np.ndarray) -> float:
    """Yaw of the minimum-area rectangle around 2-D points (an edge of the convex hull is one side)."""
    from scipy.spatial import ConvexHull, QhullError

    try:
        hull = xy[ConvexHull(xy).vertices]
    except (QhullError, ValueError):  # collinear or too few points: the principal direction
        centred = xy - xy.mean(axis=0)
        _, _, vt = np.linalg.svd(centred, full_matrices=False)
        return math.atan2(vt[0, 1], vt[0, 0])
    edges = np.diff(np.vstack([hull, hull[:1]]), axis=0)
    angles = np.unique(np.mod(np.arctan2(edges[:, 1], edges[:, 0]), np.pi / 2))
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    u, v = hull[None, :, 0] * c + hull[None, :, 1] * s, -hull[None, :, 0] * s + hull[None, :, 1] * c
    area = (u.max(1) - u.min(1)) * (v.max(1) - v.min(1))
    return float(angles[int(np.argmin(area))])


def fit_footprint(points: np.ndarray) -> Footprint:
    """Upright box of points (N >= 3, 3): the minimum-area rectangle of the horizontal footprint."""
    p = np.asarray(points, dtype=np.float64)
    yaw = _min_area_yaw(p[:, :2])
    c, s = math.cos(yaw), math.sin(yaw)
    local = np.stack([p[:, 0] * c + p[:, 1] * s, -p[:, 0] * s + p[:, 1] * c], axis=1)
    lo, hi = local.min(axis=0), local.max(axis=0)
    mid = (lo + hi) / 2
    center_xy = np.array([mid[0] * c - mid[1] * s, mid[0] * s + mid[1] * c])
    z_lo, z_hi = p[:, 2].min(), p[:, 2].max()
    return Footprint(np.array([*center_xy, (z_lo + z_hi) / 2]), yaw, np.array([*(hi - lo), z_hi - z_lo]))


def _frame(position: np.ndarray, finger_axis: np.ndarray, approach: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 1], T[:3, 2] = finger_axis, approach
    T[:3, 0] = np.cross(finger_axis, approach)
    T[:3, 3] = position
    return T


def grasp_candidates(object_points: np.ndarray, config: GraspTargetConfig | None = None) -> np.ndarray:
    """(K, 4, 4) TCP grasp poses (approach +z, fingers along y) around the object's fitted box.

    For each horizontal side narrow enough for the gripper: a top grasp (approach straight down)
    and two side grasps (horizontal approaches along the other side), each in both finger orders.
    """
    config = config or GraspTargetConfig()
    pts = np.asarray(object_points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < config.min_points:
        raise TargetError(f"only {len(pts)} object points (label 1) in the crop box, need >= {config.min_points}")
    box = fit_footprint(pts)
    down = np.array([0.0, 0.0, -1.0])
    poses = []
    for i in range(2):
        if box.size[i] > config.max_width_m:
            continue
        finger, across = box.axes[i], box.axes[1 - i]
        top = box.center.copy()
        top[2] = box.top - min(config.top_depth_m, box.size[2] / 2)
        side = box.center.copy()
        side[2] = max(box.center[2], box.bottom + config.side_min_height_m)
        for sign in (1.0, -1.0):
            poses.append(_frame(top, sign * finger, down))
            for approach in (across, -across):
                poses.append(_frame(side, sign * finger, approach))
    if not poses:
        raise TargetError(f"object footprint {box.size[0]:.3f} x {box.size[1]:.3f} m: no side is narrower than "
                          f"the gripper's usable stroke {config.max_width_m:.3f} m")
    return np.stack(poses)


@dataclass(frozen=True)
class HeldObject:
    """An object in the gripper: its points in its own frame (lowest point at z = 0), the box
    extents and the TCP pose in the object frame (object <- TCP), as PlaceTask wants them."""

    object_id: str
    object_points: np.ndarray
    extents: np.ndarray
    object_from_tcp: np.ndarray


def held_object(object_id: str, object_points_base: np.ndarray, tcp_pose_base: np.ndarray) -> HeldObject:
    """The in-hand transform after a grasp: object points and the grasp's final TCP pose, both in
    the base frame at the grasp's planning start. The object frame: the fitted box's bottom
    centre, x along its principal axis, z up."""
    pts = np.asarray(object_points_base, dtype=np.float64)
    box = fit_footprint(pts)
    T_obj = planar_matrix(box.center[0], box.center[1], box.yaw)
    T_obj[2, 3] = box.bottom
    inv = np.linalg.inv(T_obj)
    local = pts @ inv[:3, :3].T + inv[:3, 3]
    extents = np.maximum(box.size, 1e-3)
    return HeldObject(object_id, local.astype(np.float32), extents, inv @ np.asarray(tcp_pose_base, dtype=np.float64))


def placement_target(target_points: np.ndarray, min_points: int = 10) -> TargetBox:
    """The placement area's box (base frame) from its points: fitted footprint, centre z at the
    surface (median height of the points)."""
    pts = np.asarray(target_points, dtype=np.float64)
    if pts.ndim != 2 or len(pts) < min_points:
        raise TargetError(f"only {len(pts)} placement-area points (label 2) in the crop box, need >= {min_points}")
    box = fit_footprint(pts)
    center = box.center.copy()
    center[2] = float(np.median(pts[:, 2]))
    return TargetBox(center=center, size=np.array([box.size[0], box.size[1], 0.0]), yaw=box.yaw)
