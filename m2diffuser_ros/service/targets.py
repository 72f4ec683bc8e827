"""Task targets from what the node sees: grasp candidates and placement areas from the labelled
scan, targets from a detector's boxes, the in-hand transform of a grasped object, goal poses from
PoseStamped-shaped messages.

Pure numpy (no rclpy): the grasp candidates live in ``grasping/candidates.py`` and the segmentation of
a box in ``scene/segment.py`` (both re-exported here); the node calls these with base-frame points of a
SceneObservation, or the scan's world points for a box. Any failure is a TargetError whose message is
the one-line reason the service returns.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..grasping.candidates import (  # noqa: F401  (re-exported: the node and tests import them from here)
    Footprint,
    GraspTargetConfig,
    TargetError,
    fit_footprint,
    grasp_candidates,
)
from ..robot.geometry import planar_matrix  # noqa: F401  (re-exported)
from ..scene.labels import LABEL_PLACEMENT
from ..scene.segment import Box, BoxError, BoxSegmentConfig, Segment, segment_object, segment_support
from ..tasks import TargetBox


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


# ------------------------------------------------------------------ target boxes (a detector's output)
MARKER_CUBE = 1  # visualization_msgs/Marker.CUBE
MARKER_DELETE = 2  # Marker.DELETE: forget the box


def box_from_marker(msg, base_pose, world_frame: str, base_frame: str) -> Box:
    """A visualization_msgs/Marker CUBE (pose, scale, header.frame_id) as a world-frame Box.

    The frame may be the world frame or the base frame (composed with the base pose); any other
    frame, another marker type, a non-finite pose or a non-positive size is a TargetError naming it.
    """
    if int(msg.type) != MARKER_CUBE:
        raise TargetError(f"the box must be a Marker of type CUBE ({MARKER_CUBE}), got type {int(msg.type)}")
    size = np.array([msg.scale.x, msg.scale.y, msg.scale.z], dtype=np.float64)
    if not np.isfinite(size).all() or (size <= 0).any():
        raise TargetError(f"the box's scale must be finite and > 0 on every axis, got {size.tolist()}")
    T = pose_matrix(msg.pose)
    frame = str(msg.header.frame_id)
    if frame == base_frame:
        T = planar_matrix(base_pose.x, base_pose.y, base_pose.yaw) @ T
    elif frame != world_frame:
        raise TargetError(f"the box is given in frame {frame!r}, which the node cannot resolve: use the world frame "
                          f"{world_frame!r} or the base frame {base_frame!r}")
    return Box(T, size)


def label_box(points: np.ndarray, labels: np.ndarray | None, box: Box, label: int, margin: float,
              clearance: float = 0.01, config: BoxSegmentConfig | None = None) -> tuple[np.ndarray, Segment]:
    """Labels (N,) with ``label`` on the target the box holds and nowhere else: for an object (label 1) the
    object standing in the box (``segment_object``: the support, neighbours reaching in and noise stay
    scene), for a placement area (label 2) the support's surface in the box (``segment_support``: what stands
    on it stays scene). The box replaces whatever the scan said of that label (a cloud without labels starts
    as all scene). Returns (labels, the Segment); TargetError naming the problem (an empty box, nothing above
    the support, two objects, no surface to place on)."""
    out = np.zeros(len(points), np.int64) if labels is None else np.asarray(labels, np.int64).copy()
    out[out == label] = 0
    try:
        if label == LABEL_PLACEMENT:
            segment = segment_support(points, box, margin, config)
        else:
            segment = segment_object(points, box, margin, clearance, config)
    except BoxError as exc:
        raise TargetError(str(exc)) from exc
    out[segment.indices] = label
    return out, segment


def describe_segment(segment: Segment, label: int) -> str:
    """What the box gave, for the response: how many of its points are the target, and what stayed scene."""
    n = len(segment.indices)
    if label == LABEL_PLACEMENT:
        return (f"{n} of {segment.in_box} scan points in the box are the surface at z = {segment.support.height:.3f} m, "
                f"the other {segment.in_box - n} (what stands on it) stay scene")
    left = f", {segment.clusters_left} other cluster(s) stay scene" if segment.clusters_left else ""
    return f"{n} of {segment.in_box} scan points in the box are the object ({segment.describe_support()}{left})"
