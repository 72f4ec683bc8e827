"""One planning request, prepared and executed: the logic planner_node and the offline bag replay share.

``RequestSession`` holds what persists between requests (the held object, the last plan's arm, the
request counter, the observation cache) and does every step of a request: frame checks, the goal
in the base frame, the cached observation, the grasp / place / goal task, the arm's start
configuration, the per-request seed ``planner.seed + k`` when ``reseed``, re-timing with toppra,
the controller-rule checks and the held object after a grasp. What differs between the callers
comes in as parameters: how an input is fetched and judged fresh (header stamps on the node,
receive time in a bag), which message class the trajectories are built with, and publishing.
Pure Python (no rclpy), so the bag replay uses it too.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

import numpy as np
import torch

from ..robot import ARM_JOINTS, home_configuration
from ..robot.timing import TimedTrajectory, TimingError, retime
from ..scene.crop import check_cloud_frame
from ..scene.labels import LABEL_OBJECT, LABEL_PLACEMENT, SEGMENT_GOAL, SEGMENT_OBJECT, SEGMENT_PLACEMENT
from ..scene.observation import SceneConfig, build_observation_from_cloud
from ..scene.pointcloud import decode_pointcloud2
from ..scene.pose import planar_pose_from_message
from ..tasks import GoalTask, GraspTask, PlaceTask
from ..units import NS_PER_S
from .config import PlannerNodeConfig
from .markers import PlanGeometry, plan_geometry
from .observation_cache import ObservationCache, observation_key
from .targets import (
    HeldObject,
    TargetError,
    box_from_marker,
    describe_segment,
    goal_in_base,
    grasp_candidates,
    held_object,
    label_box,
    placement_target,
)
from .trajectory import TRAJECTORY_PARTS, check_joint_trajectory, trajectory_parts

SEGMENTS = {"grasp": SEGMENT_OBJECT, "place": SEGMENT_PLACEMENT, "goal": SEGMENT_GOAL}
INPUT_NAMES = {"scan": "scan", "pose": "base pose", "goal": "goal pose"}  # input role -> name in refusals

# (role, max_age_s) -> the latest message of that input; raises PlanRefused if there is none or it is too old
FreshInput = Callable[[str, float], Any]
# () -> (the latest JointState or None, its age in seconds)
JointStateInput = Callable[[], tuple[Any, float]]
# kind ("grasp" / "place") -> the latest usable target box Marker of that kind, or None
BoxInput = Callable[[str], Any]
BOX_LABELS = {"grasp": LABEL_OBJECT, "place": LABEL_PLACEMENT}


class PlanRefused(Exception):
    """A request that cannot be planned or published; the message is the one-line reason."""


def not_received(role: str, topic: str, type_name: str) -> PlanRefused:
    """The refusal of a request whose ``role`` input has not arrived yet."""
    return PlanRefused(f"no {INPUT_NAMES[role]} received yet on {topic} ({type_name})")


@dataclass(frozen=True)
class Prepared:
    """A request ready for MotionPlanner.plan: the task, the observation, q0 and the base pose."""

    kind: str
    task: object
    observation: object
    q0: np.ndarray
    pose: object
    observation_cached: bool
    prepare_s: float
    notes: tuple[str, ...] = ()  # what the response should say about the inputs (a target box, ...)


@dataclass
class Executed:
    """A planned request: the PlanResult and its seed, and when valid the re-timed world trajectory,
    its JointTrajectory messages (part -> message, see TRAJECTORY_PARTS) and geometry."""

    prepared: Prepared
    result: object
    seed: int
    robot: object
    timed: TimedTrajectory | None = None
    refused: str = ""
    messages: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict)

    @property
    def published(self) -> bool:
        return self.timed is not None

    @cached_property
    def geometry(self) -> PlanGeometry | None:
        """The TCP path and collision spheres of a published plan, for the markers (computed once, on first use)."""
        return plan_geometry(self.robot, self.result.world_trajectory) if self.published else None


class RequestSession:
    """planner_node's request logic and the state it keeps from one request to the next."""

    def __init__(self, planner, node_config: PlannerNodeConfig | None = None, scene_config: SceneConfig | None = None,
                 held: HeldObject | None = None):
        self.planner = planner
        self.robot = planner.robot
        self.config = node_config or PlannerNodeConfig()
        self.scene_config = scene_config or SceneConfig()
        self.held = held
        self.last_arm: np.ndarray | None = None
        self.requests = 0
        self.observations = ObservationCache(size=4)  # re-planning on one scan reuses its observation
        self.velocity_limits = self.robot.velocity_limits(torch.float64).numpy()

    def arm_configuration(self, joints_msg, age_s: float) -> np.ndarray:
        """The arm's start: the joint state if recent and complete, else the last plan's end or home."""
        cfg = self.config.arm_state
        if joints_msg is not None and (cfg.max_age_s == 0 or age_s <= cfg.max_age_s):
            named = dict(zip(joints_msg.name, np.asarray(joints_msg.position, np.float64).tolist()))
            if all(j in named for j in ARM_JOINTS):
                return np.array([named[j] for j in ARM_JOINTS], dtype=np.float64)
        if cfg.fallback == "last_plan" and self.last_arm is not None:
            return self.last_arm.copy()
        return home_configuration(torch.float64).numpy()[3:]

    def target_box(self, kind: str, boxes: BoxInput | None, pose):
        """The world-frame Box of a grasp / place request's box input, None without one (PlanRefused if unusable)."""
        msg = boxes(kind) if boxes is not None and kind in BOX_LABELS else None
        if msg is None:
            return None
        cfg = self.config
        try:
            box = box_from_marker(msg, pose, cfg.world_frame, cfg.base_frame)
        except TargetError as exc:
            topic = cfg.target_boxes.grasp_topic if kind == "grasp" else cfg.target_boxes.place_topic
            raise PlanRefused(f"bad target box on {topic}: {exc}") from exc
        return box

    def base_pose(self, pose_msg, cloud_msg):
        """The planar base pose of a request, its frames checked against the config and the scan's."""
        cfg = self.config
        try:
            pose = planar_pose_from_message(pose_msg, self.scene_config.max_tilt_deg, cfg.base_frame)
        except ValueError as exc:
            raise PlanRefused(f"bad base pose: {exc}") from exc
        if pose.frame_id != cfg.world_frame:
            raise PlanRefused(f"frames disagree: the base pose is given in {pose.frame_id!r}, but world_frame is "
                              f"{cfg.world_frame!r}")
        if pose.child_frame_id != cfg.base_frame:
            raise PlanRefused(f"frames disagree: the base pose tracks {pose.child_frame_id!r}, but base_frame is "
                              f"{cfg.base_frame!r}")
        if str(cloud_msg.header.frame_id) != pose.frame_id:
            try:
                check_cloud_frame(str(cloud_msg.header.frame_id), pose)
            except ValueError as exc:
                raise PlanRefused(f"frames disagree: {exc}") from exc
        return pose

    def build_observation(self, kind: str, cloud_msg, pose, task_points, box):
        """(observation, notes) of a request's scan: decoded, labelled by the target box if any, observed."""
        cfg = self.config
        try:
            cloud = decode_pointcloud2(cloud_msg, self.scene_config.label_field)
        except ValueError as exc:
            raise PlanRefused(f"malformed scan: {exc}") from exc
        notes = ()
        if box is not None:
            topic = cfg.target_boxes.grasp_topic if kind == "grasp" else cfg.target_boxes.place_topic
            boxes = cfg.target_boxes
            try:
                labels, segment = label_box(cloud.points, cloud.labels, box, BOX_LABELS[kind], boxes.margin_m,
                                            boxes.support_clearance_m, boxes.segmentation)
            except TargetError as exc:
                raise PlanRefused(f"bad target box on {topic}: {exc}") from exc
            replaced = "; the box replaces the scan's labels" if cloud.labels is not None else ""
            notes = (f"target from {topic}: {describe_segment(segment, BOX_LABELS[kind])}{replaced}",)
            cloud = dataclasses.replace(cloud, labels=labels)
        try:
            return build_observation_from_cloud(cloud, pose, SEGMENTS[kind], self.scene_config, cfg.sampling_seed,
                                                task_points), notes
        except ValueError as exc:
            raise PlanRefused(f"cannot build the observation: {exc}") from exc

    def make_task(self, kind: str, observation, goal_base):
        """The GraspTask / PlaceTask / GoalTask of a request from its observation (PlanRefused without a target)."""
        try:
            if kind == "grasp":
                object_points = observation.points[observation.labels == LABEL_OBJECT]
                return GraspTask("object", object_points, grasp_candidates(object_points, self.config.grasp))
            if kind == "place":
                target = observation.points[observation.labels == LABEL_PLACEMENT]
                held = self.held
                return PlaceTask(held.object_id, held.object_from_tcp, held.object_points, held.extents, target,
                                 placement_target(target))
            return GoalTask(goal_base)
        except (TargetError, ValueError) as exc:
            raise PlanRefused(f"no usable {kind} target: {exc}") from exc

    def prepare_request(self, kind: str, fresh: FreshInput, joint_state: JointStateInput,
                        boxes: BoxInput | None = None) -> Prepared:
        """Check the inputs and build the observation and the task of a request (PlanRefused if unusable).

        A grasp or place request with a target box (``boxes``) takes its target from what the box holds, the
        object standing in it or the support's surface in it, segmented from the scan, whatever the scan's
        labels say (a cloud with no label field at all works too)."""
        start = time.perf_counter()
        cfg = self.config
        if kind == "place" and self.held is None:
            raise PlanRefused("nothing is held: plan_place needs a successful plan_grasp first (or it was released)")
        cloud_msg = fresh("scan", cfg.scan.max_age_s)
        pose_msg = fresh("pose", cfg.pose.max_age_s)
        goal_msg = fresh("goal", 0.0) if kind == "goal" else None
        pose = self.base_pose(pose_msg, cloud_msg)
        goal_base = task_points = None
        if kind == "goal":
            try:
                goal_base = goal_in_base(goal_msg, pose, cfg.world_frame, cfg.base_frame)
            except TargetError as exc:
                raise PlanRefused(str(exc)) from exc
            n = self.scene_config.sampling.num_task_points
            task_points = self.robot.gripper_points_at_pose(torch.as_tensor(goal_base), n).numpy().astype(np.float32)
        box = self.target_box(kind, boxes, pose)
        box_key = None if box is None else (box.pose.tobytes(), box.size.tobytes(), cfg.target_boxes)
        key = (*observation_key(cloud_msg, pose, SEGMENTS[kind], task_points, cfg.sampling_seed), box_key)
        (observation, notes), cached = self.observations.get_or_build(
            key, lambda: self.build_observation(kind, cloud_msg, pose, task_points, box))
        task = self.make_task(kind, observation, goal_base)
        q0 = np.concatenate([[0.0, 0.0, 0.0], self.arm_configuration(*joint_state())])
        return Prepared(kind, task, observation, q0, pose, cached, time.perf_counter() - start, notes)

    def start_stamp_ns(self, now_ns: int) -> int:
        """The header stamp of a plan's trajectories published at ``now_ns``: ``output.start_delay_s`` later
        (0 when the delay is 0: each controller starts on receipt)."""
        delay = self.config.output.start_delay_s
        return int(now_ns + round(delay * NS_PER_S)) if delay > 0 else 0

    def execute_request(self, prepared: Prepared, joint_trajectory: Callable,
                        publish: Callable[[Executed], None] | None = None, now_ns: Callable[[], int] | None = None
                        ) -> Executed:
        """Plan, re-time and check a prepared request, the trajectories made by ``joint_trajectory(timed,
        joint_names, frame_id=..., stamp_ns=...)``, every part with the start stamp of ``start_stamp_ns(now_ns())``
        (``now_ns`` None: a zero stamp); when valid, ``publish(executed)`` and then remember the arm and, after
        a grasp, the held object. A request that cannot be published comes back with ``refused`` set."""
        cfg = self.config
        seed = self.planner.config.seed + (self.requests if cfg.reseed else 0)
        self.requests += 1
        t0 = time.perf_counter()
        result = self.planner.plan(prepared.task, prepared.observation, prepared.q0, seed=seed)
        out = Executed(prepared, result, seed, self.robot, timings_s={"plan_s": time.perf_counter() - t0})
        if not result.success:
            out.refused = f"no valid trajectory: {result.summary()}"
            return out
        t0 = time.perf_counter()
        try:
            # in the world frame: base_x / base_y are joints along the world axes, as the base controller
            # gets them, so their URDF velocity limits hold per world axis
            timed = retime(result.world_trajectory, cfg.timing, self.velocity_limits)
        except (TimingError, ValueError) as exc:
            out.refused = f"re-timing failed: {exc}"
            return out
        stamp_ns = self.start_stamp_ns(now_ns()) if now_ns is not None else 0
        out.messages = trajectory_parts(timed, cfg.world_frame, joint_trajectory, stamp_ns)
        for part, joints, _ in TRAJECTORY_PARTS:
            problems = check_joint_trajectory(out.messages[part], joints)
            if problems:
                out.refused = f"internal error: the {part} trajectory breaks controller rules: {'; '.join(problems)}"
                return out
        out.timed = timed
        if publish is not None:
            publish(out)  # the trajectories first, then the geometry for the markers, as the node always did
        _ = out.geometry  # computed now (within retime_s) unless publish did
        out.timings_s["retime_s"] = time.perf_counter() - t0
        self.last_arm = result.trajectory[-1, 3:].copy()
        if prepared.kind == "grasp":
            tcp = self.robot.tcp_pose(torch.as_tensor(result.trajectory[-1])).numpy()
            self.held = held_object(prepared.task.object_id, prepared.task.object_points, tcp)
        return out
