"""planner_node: the rclpy adapter over MotionPlanner.

Inputs (latest of each kept with its stamp): the labelled scan (PointCloud2), the base pose
(Odometry / PoseStamped / TransformStamped), the arm's joint states, the goal pose (PoseStamped
on ~/goal_pose). Services (std_srvs/Trigger): ~/plan_grasp, ~/plan_place, ~/plan_goal, ~/release.
Outputs on success: ~/trajectory (whole body, transient local), the arm and base parts for
joint_trajectory_controller, and ~/markers. Plans run in their own callback group on a
MultiThreadedExecutor, so inputs keep arriving during a plan; a second request is answered "busy".
"""

from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass

import numpy as np
import torch
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from ..planner.timing import TimingError, retime
from ..robot import ARM_JOINTS, JOINT_NAMES, RobotModel, home_configuration
from ..scene.crop import check_cloud_frame
from ..scene.labels import LABEL_OBJECT, LABEL_PLACEMENT, SEGMENT_GOAL, SEGMENT_OBJECT, SEGMENT_PLACEMENT
from ..scene.observation import build_observation_from_cloud
from ..scene.pointcloud import decode_pointcloud2, stamp_to_ns
from ..scene.pose import planar_pose_from_message
from ..tasks import GoalTask, GraspTask, PlaceTask
from . import params
from .config import PlannerNodeConfig
from .markers import marker_array, plan_geometry
from .observation_cache import ObservationCache, observation_key
from .qos import command_qos, latched_qos, stream_qos
from .startup import default_planner_config, default_scene_config, load_planner, warm_up
from .targets import HeldObject, TargetError, goal_in_base, grasp_candidates, held_object, placement_target
from .trajectory import check_joint_trajectory, trajectory_messages

POSE_MESSAGES = {"odometry": Odometry, "pose_stamped": PoseStamped, "transform_stamped": TransformStamped}
POSE_TYPE_NAMES = {"odometry": "nav_msgs/Odometry", "pose_stamped": "geometry_msgs/PoseStamped",
                   "transform_stamped": "geometry_msgs/TransformStamped"}
KINDS = ("grasp", "place", "goal")


class PlanRefused(Exception):
    """A request that cannot be planned; the message is the service response's one-line reason."""


class Latest:
    """The latest message on a topic with its receive time and a running count (thread-safe)."""

    def __init__(self, topic: str, type_name: str):
        self.topic, self.type_name = topic, type_name
        self._lock = threading.Lock()
        self.msg = None
        self.received_ns = 0
        self.count = 0

    def update(self, msg, received_ns: int) -> None:
        with self._lock:
            self.msg, self.received_ns = msg, received_ns
            self.count += 1

    def snapshot(self):
        with self._lock:
            return self.msg, self.received_ns


@dataclass(frozen=True)
class Prepared:
    """A request ready for MotionPlanner.plan: the task, the observation, q0 and the base pose."""

    kind: str
    task: object
    observation: object
    q0: np.ndarray
    pose: object
    observation_cached: bool


@dataclass
class PlanOutcome:
    """What one request produced (for the response, the log, tests and the benchmark)."""

    kind: str
    success: bool
    message: str
    seconds: float
    plan_seconds: float = 0.0
    duration_s: float = 0.0


class PlannerNode(Node):
    """M2Diffuser planning services for a 10-DoF mobile manipulator.

    planner: an already loaded MotionPlanner to use instead of loading ``checkpoint`` (tests,
    m2diffuser-sim, the benchmark); its own config then applies and ``planner.*`` is informative.
    Raises StartupError (one line) when the checkpoint is missing or does not fit the code.
    """

    def __init__(self, node_name: str = "planner_node", *, planner=None, **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        self.config: PlannerNodeConfig = params.declare_config(self, PlannerNodeConfig)
        planner_config = params.declare_config(self, default_planner_config(), "planner.")
        self.scene_config = params.declare_config(self, default_scene_config(), "scene.")
        cfg = self.config
        if planner is None:
            planner = load_planner(cfg.checkpoint, planner_config, RobotModel())
        self.planner = planner
        self.robot = planner.robot
        self._velocity_limits = self.robot.velocity_limits(torch.float64).numpy()
        if cfg.warmup:
            seconds = warm_up(self.planner, self.scene_config, cfg.timing)
            self.get_logger().info(f"warm-up plan done in {seconds:.2f} s")

        self._busy = threading.Lock()
        self._active: tuple[str, float] | None = None
        self.held: HeldObject | None = None
        self._last_arm: np.ndarray | None = None
        self.outcomes: list[PlanOutcome] = []
        self.observations = ObservationCache(size=4)
        self._requests = 0

        inputs = MutuallyExclusiveCallbackGroup()
        services = ReentrantCallbackGroup()
        self.scan = Latest(self.resolve_topic_name(cfg.scan.topic), "sensor_msgs/PointCloud2")
        self.pose = Latest(self.resolve_topic_name(cfg.pose.topic), POSE_TYPE_NAMES[cfg.pose.type])
        self.joints = Latest(self.resolve_topic_name(cfg.arm_state.topic), "sensor_msgs/JointState")
        self.goal = Latest(self.resolve_topic_name(cfg.goal_topic), "geometry_msgs/PoseStamped")
        self.create_subscription(PointCloud2, cfg.scan.topic, self._store(self.scan),
                                 stream_qos(cfg.scan.reliability, cfg.scan.depth), callback_group=inputs)
        self.create_subscription(POSE_MESSAGES[cfg.pose.type], cfg.pose.topic, self._store(self.pose),
                                 stream_qos(cfg.pose.reliability, cfg.pose.depth), callback_group=inputs)
        self.create_subscription(JointState, cfg.arm_state.topic, self._store(self.joints), stream_qos("best_effort", 5),
                                 callback_group=inputs)
        self.create_subscription(PoseStamped, cfg.goal_topic, self._store(self.goal), 10, callback_group=inputs)

        self.trajectory_pub = self.create_publisher(JointTrajectory, cfg.output.trajectory_topic, latched_qos())
        self.arm_pub = self.create_publisher(JointTrajectory, cfg.output.arm_topic, command_qos())
        self.base_pub = self.create_publisher(JointTrajectory, cfg.output.base_topic, command_qos())
        self.markers_pub = self.create_publisher(MarkerArray, cfg.output.markers_topic, latched_qos())
        for kind in KINDS:
            self.create_service(Trigger, f"~/plan_{kind}", self._service(kind), callback_group=services)
        self.create_service(Trigger, "~/release", self._release, callback_group=services)
        self.get_logger().info(
            f"ready: {type(self.planner.model).__name__ if self.planner.model is not None else 'no model'} "
            f"({self.planner.config.method}, {self.planner.config.num_candidates} candidates); scan on "
            f"{self.scan.topic}, pose ({cfg.pose.type}) on {self.pose.topic}; services "
            f"{self.get_fully_qualified_name()}/plan_grasp|plan_place|plan_goal|release")

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _store(self, latest: Latest):
        def callback(msg) -> None:
            latest.update(msg, self._now_ns())
        return callback

    def _fresh(self, latest: Latest, max_age_s: float, what: str):
        msg, _ = latest.snapshot()
        if msg is None:
            raise PlanRefused(f"no {what} received yet on {latest.topic} ({latest.type_name})")
        if max_age_s > 0:
            age = (self._now_ns() - stamp_to_ns(msg.header.stamp)) / 1e9
            if age > max_age_s:
                raise PlanRefused(f"{what} is too old: stamped {age:.2f} s ago, more than the "
                                  f"{max_age_s:g} s allowed ({latest.topic})")
        return msg

    def _arm_configuration(self) -> np.ndarray:
        cfg = self.config.arm_state
        msg, received_ns = self.joints.snapshot()
        if msg is not None and (cfg.max_age_s == 0 or (self._now_ns() - received_ns) / 1e9 <= cfg.max_age_s):
            named = dict(zip(msg.name, msg.position))
            if all(j in named for j in ARM_JOINTS):
                return np.array([named[j] for j in ARM_JOINTS], dtype=np.float64)
        if cfg.fallback == "last_plan" and self._last_arm is not None:
            return self._last_arm.copy()
        return home_configuration(torch.float64).numpy()[3:]

    # ------------------------------------------------------------------ services
    def _service(self, kind: str):
        def callback(request, response):
            outcome = self.plan_request(kind)
            response.success, response.message = outcome.success, outcome.message
            return response
        return callback

    def _release(self, request, response):
        if not self._busy.acquire(blocking=False):  # a running plan_grasp may be about to set the held object
            active = self._active[0] if self._active else "?"
            response.success, response.message = False, f"busy: a plan_{active} request is running; release after it"
            return response
        try:
            if self.held is None:
                response.success, response.message = False, "nothing is held"
            else:
                response.success, response.message = True, f"released {self.held.object_id!r}"
                self.held = None
        finally:
            self._busy.release()
        return response

    def plan_request(self, kind: str) -> PlanOutcome:
        """Plan one request end to end; never raises (failures come back as the outcome's message)."""
        start = time.perf_counter()
        if not self._busy.acquire(blocking=False):
            active, since = self._active or ("?", start)
            return PlanOutcome(kind, False, f"busy: a plan_{active} request has been planning for "
                                            f"{start - since:.1f} s; try again when it is answered", 0.0)
        self._active = (kind, start)
        try:
            outcome = self._plan(kind, start)
        except PlanRefused as exc:
            outcome = PlanOutcome(kind, False, str(exc), time.perf_counter() - start)
        except Exception as exc:  # a bug must not take the node down; say what it was
            self.get_logger().error(f"plan_{kind} failed:\n{traceback.format_exc()}")
            outcome = PlanOutcome(kind, False, f"internal error: {type(exc).__name__}: {exc}", time.perf_counter() - start)
        finally:
            self._active = None
            self._busy.release()
        if outcome.success:  # rclpy wants one severity per call site
            self.get_logger().info(f"plan_{kind}: {outcome.message}")
        else:
            self.get_logger().warning(f"plan_{kind}: {outcome.message}")
        self.outcomes.append(outcome)
        return outcome

    # ------------------------------------------------------------------ planning
    def _plan(self, kind: str, start: float) -> PlanOutcome:
        return self.execute(self.prepare(kind), start)

    def prepare(self, kind: str) -> Prepared:
        """Check the inputs and build the observation and the task of a request (PlanRefused if unusable)."""
        cfg = self.config
        if kind == "place" and self.held is None:
            raise PlanRefused("nothing is held: plan_place needs a successful plan_grasp first (or it was released)")
        cloud_msg = self._fresh(self.scan, cfg.scan.max_age_s, "scan")
        pose_msg = self._fresh(self.pose, cfg.pose.max_age_s, "base pose")
        goal_msg = self._fresh(self.goal, 0.0, "goal pose") if kind == "goal" else None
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

        goal_base = task_points = None
        if kind == "goal":
            try:
                goal_base = goal_in_base(goal_msg, pose, cfg.world_frame, cfg.base_frame)
            except TargetError as exc:
                raise PlanRefused(str(exc)) from exc
            n = self.scene_config.sampling.num_task_points
            task_points = self.robot.gripper_points_at_pose(torch.as_tensor(goal_base), n).numpy().astype(np.float32)
        segment = {"grasp": SEGMENT_OBJECT, "place": SEGMENT_PLACEMENT, "goal": SEGMENT_GOAL}[kind]
        key = observation_key(cloud_msg, pose, segment, task_points, cfg.sampling_seed)

        def build():
            try:
                cloud = decode_pointcloud2(cloud_msg, self.scene_config.label_field)
            except ValueError as exc:
                raise PlanRefused(f"malformed scan: {exc}") from exc
            try:
                return build_observation_from_cloud(cloud, pose, segment, self.scene_config, cfg.sampling_seed,
                                                    task_points)
            except ValueError as exc:
                raise PlanRefused(f"cannot build the observation: {exc}") from exc

        observation, cached = self.observations.get_or_build(key, build)
        try:
            if kind == "grasp":
                object_points = observation.points[observation.labels == LABEL_OBJECT]
                task = GraspTask("object", object_points, grasp_candidates(object_points, cfg.grasp))
            elif kind == "place":
                target = observation.points[observation.labels == LABEL_PLACEMENT]
                held = self.held
                task = PlaceTask(held.object_id, held.object_from_tcp, held.object_points, held.extents, target,
                                 placement_target(target))
            else:
                task = GoalTask(goal_base)
        except (TargetError, ValueError) as exc:
            raise PlanRefused(f"no usable {kind} target: {exc}") from exc
        q0 = np.concatenate([[0.0, 0.0, 0.0], self._arm_configuration()])
        return Prepared(kind, task, observation, q0, pose, cached)

    def execute(self, prepared: Prepared, start: float | None = None) -> PlanOutcome:
        """Plan, re-time, check and publish a prepared request (PlanRefused if no valid trajectory)."""
        start = time.perf_counter() if start is None else start
        cfg, kind = self.config, prepared.kind
        seed = self.planner.config.seed + (self._requests if cfg.reseed else 0)
        self._requests += 1
        result = self.planner.plan(prepared.task, prepared.observation, prepared.q0, seed=seed)
        if not result.success:
            raise PlanRefused(f"no valid trajectory: {result.summary()}")
        try:
            # in the world frame: base_x / base_y are joints along the world axes, as the base controller
            # gets them, so their URDF velocity limits hold per world axis
            timed = retime(result.world_trajectory, cfg.timing, self._velocity_limits)
        except (TimingError, ValueError) as exc:
            raise PlanRefused(f"re-timing failed: {exc}") from exc
        messages = trajectory_messages(timed, cfg.world_frame)
        for name, msg, joints in (("whole-body", messages.whole, JOINT_NAMES), ("arm", messages.arm, ARM_JOINTS),
                                  ("base", messages.base, JOINT_NAMES[:3])):
            problems = check_joint_trajectory(msg, joints)
            if problems:
                raise PlanRefused(f"internal error: the {name} trajectory breaks controller rules: {'; '.join(problems)}")
        self.trajectory_pub.publish(messages.whole)
        if cfg.output.publish_split:
            self.arm_pub.publish(messages.arm)
            self.base_pub.publish(messages.base)
        self.markers_pub.publish(marker_array(plan_geometry(self.robot, result.world_trajectory), cfg.world_frame,
                                              self.get_clock().now().to_msg(), cfg.output.marker_lifetime_s))
        self._last_arm = result.trajectory[-1, 3:].copy()
        if kind == "grasp":
            tcp = self.robot.tcp_pose(torch.as_tensor(result.trajectory[-1])).numpy()
            self.held = held_object(prepared.task.object_id, prepared.task.object_points, tcp)
        seconds = time.perf_counter() - start
        message = f"{result.summary()} | {timed.duration:.1f} s trajectory published | request {seconds:.2f} s"
        return PlanOutcome(kind, True, message, seconds, result.timings.get("total", 0.0), timed.duration)
