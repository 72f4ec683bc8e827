"""planner_node: the rclpy adapter over MotionPlanner.

Inputs (latest of each kept with its stamp): the scan (PointCloud2, labelled or not), the base pose
(Odometry / PoseStamped / TransformStamped), the arm's joint states, the goal pose (PoseStamped
on ~/goal_pose), and target boxes (Marker CUBE on ~/target_box and ~/place_box) that stand in for the
scan's labels. Services (std_srvs/Trigger): ~/plan_grasp, ~/plan_place, ~/plan_goal, ~/release.
Outputs on success: ~/trajectory (whole body, transient local), the arm and base parts for
joint_trajectory_controller, and ~/markers. Plans run in their own callback group on a
multi-threaded executor (ros/executor.py), so inputs keep arriving during a plan; a second request is
answered "busy". The scan has a callback group of its own and a reliable subscription by default (a
scan of 200k points is a few MB in many DDS fragments: a best-effort reader loses the whole scan with
any one fragment). A request waits up to ``scan.wait_s`` for a scan that arrives after it, so a scan
published just before the request is the one it plans on; the response names the scan's stamp.
Each request's steps are request_core's (shared with the offline bag replay); this node adds the
inputs judged by header stamps, the rclpy messages and publishing.
"""

from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass, replace

from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState, PointCloud2
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import Marker, MarkerArray

from ..robot import RobotModel
from ..service.config import PlannerNodeConfig
from ..service.request_core import INPUT_NAMES, Executed, PlanRefused, Prepared, RequestSession, not_received
from ..service.startup import default_planner_config, default_scene_config, load_planner, warm_up
from ..service.targets import HeldObject
from ..units import NS_PER_S, stamp_to_ns
from . import params
from .markers import marker_array
from .qos import command_qos, latched_qos, stream_qos
from .trajectory import joint_trajectory

NODE_TORCH_THREADS = 1  # the node's default planner.threads (config/planner.yaml's 2 is for a CPU of its own)

POSE_MESSAGES = {"odometry": Odometry, "pose_stamped": PoseStamped, "transform_stamped": TransformStamped}
POSE_TYPE_NAMES = {"odometry": "nav_msgs/Odometry", "pose_stamped": "geometry_msgs/PoseStamped",
                   "transform_stamped": "geometry_msgs/TransformStamped"}
KINDS = ("grasp", "place", "goal")
__all__ = ["KINDS", "Latest", "PlanOutcome", "PlanRefused", "PlannerNode", "Prepared"]


class Latest:
    """The latest message on a topic with its receive time and a running count (thread-safe).

    ``wait_newer(count, timeout)`` blocks until a message beyond the ``count``-th has come (or the timeout)."""

    def __init__(self, topic: str, type_name: str):
        self.topic, self.type_name = topic, type_name
        self._changed = threading.Condition()
        self.msg = None
        self.received_ns = 0
        self.count = 0

    def update(self, msg, received_ns: int) -> None:
        with self._changed:
            self.msg, self.received_ns = msg, received_ns
            self.count += 1
            self._changed.notify_all()

    def snapshot(self):
        with self._changed:
            return self.msg, self.received_ns

    def wait_newer(self, count: int, timeout_s: float) -> bool:
        """True once more than ``count`` messages have come, False after ``timeout_s`` without."""
        with self._changed:
            return self._changed.wait_for(lambda: self.count > count, timeout=max(0.0, timeout_s))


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
        # One torch thread unless planner.threads says otherwise: beside the executor's and DDS's threads, two
        # torch threads made a plan 2-5x slower in the one-process ROS demo (docs/decisions/threads.md).
        planner_config = params.declare_config(self, replace(default_planner_config(), threads=NODE_TORCH_THREADS), "planner.")
        self.scene_config = params.declare_config(self, default_scene_config(), "scene.")
        cfg = self.config
        self._busy = threading.Lock()
        self._active: tuple[str, float] | None = None
        self._scan_count_at_request, self._scan_used, self._request_ns = 0, None, 0
        self.outcomes: list[PlanOutcome] = []
        # The inputs subscribe before the model loads and warms up: DDS matches the publishers meanwhile, and the
        # latest scan waits in the reader for the first spin, so the first request has it.
        self._subscribe_inputs(cfg)
        if planner is None:
            planner = load_planner(cfg.checkpoint, planner_config, RobotModel())
        self.session = RequestSession(planner, cfg, self.scene_config)  # the planner, held object, last arm, ...
        self.robot = planner.robot
        self.observations = self.session.observations
        if cfg.warmup:
            seconds = warm_up(self.planner, self.scene_config, cfg.timing)
            self.get_logger().info(f"warm-up plan done in {seconds:.2f} s")

        services = ReentrantCallbackGroup()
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

    def _subscribe_inputs(self, cfg: PlannerNodeConfig) -> None:
        """The input subscriptions. The scan has a callback group of its own, so the 50 Hz pose and the joint
        states never hold it back; the small inputs share another."""
        scans, inputs = MutuallyExclusiveCallbackGroup(), MutuallyExclusiveCallbackGroup()
        self.scan = Latest(self.resolve_topic_name(cfg.scan.topic), "sensor_msgs/PointCloud2")
        self.pose = Latest(self.resolve_topic_name(cfg.pose.topic), POSE_TYPE_NAMES[cfg.pose.type])
        self.joints = Latest(self.resolve_topic_name(cfg.arm_state.topic), "sensor_msgs/JointState")
        self.goal = Latest(self.resolve_topic_name(cfg.goal_topic), "geometry_msgs/PoseStamped")
        boxes = cfg.target_boxes
        self.boxes = {"grasp": Latest(self.resolve_topic_name(boxes.grasp_topic), "visualization_msgs/Marker"),
                      "place": Latest(self.resolve_topic_name(boxes.place_topic), "visualization_msgs/Marker")}
        self._subscribed_ns = self._now_ns()
        self.create_subscription(PointCloud2, cfg.scan.topic, self._store_scan,
                                 stream_qos(cfg.scan.reliability, cfg.scan.depth), callback_group=scans,
                                 event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self._scan_qos_mismatch))
        self.create_subscription(POSE_MESSAGES[cfg.pose.type], cfg.pose.topic, self._store(self.pose),
                                 stream_qos(cfg.pose.reliability, cfg.pose.depth), callback_group=inputs)
        self.create_subscription(JointState, cfg.arm_state.topic, self._store(self.joints), stream_qos("best_effort", 5),
                                 callback_group=inputs)
        self.create_subscription(PoseStamped, cfg.goal_topic, self._store(self.goal), 10, callback_group=inputs)
        for kind, topic in (("grasp", boxes.grasp_topic), ("place", boxes.place_topic)):
            self.create_subscription(Marker, topic, self._store(self.boxes[kind]), 10, callback_group=inputs)

    def _scan_qos_mismatch(self, event) -> None:
        self.get_logger().error(
            f"a publisher on {self.scan.topic} does not match the scan subscription's QoS (scan.reliability: "
            f"{self.config.scan.reliability}): no scan comes from it. A best-effort publisher needs "
            f"scan.reliability: best_effort")

    @property
    def planner(self):
        """The MotionPlanner the requests use (replaceable, e.g. by tests)."""
        return self.session.planner

    @planner.setter
    def planner(self, value) -> None:
        self.session.planner = value

    @property
    def held(self) -> HeldObject | None:
        """The object in the gripper after a successful plan_grasp (None once released)."""
        return self.session.held

    @held.setter
    def held(self, value: HeldObject | None) -> None:
        self.session.held = value

    # ------------------------------------------------------------------ inputs
    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _store(self, latest: Latest):
        def callback(msg) -> None:
            latest.update(msg, self._now_ns())
        return callback

    def _store_scan(self, msg) -> None:
        self.scan.update(msg, self._now_ns())
        if self.scan.count == 1:
            self.get_logger().info(f"first scan: {msg.width * msg.height} points on {self.scan.topic}, "
                                   f"{(self.scan.received_ns - self._subscribed_ns) / 1e9:.2f} s after subscribing")

    def _fresh(self, role: str, max_age_s: float):
        """The latest scan / pose / goal, judged by its header stamp (PlanRefused if none or too old)."""
        latest = {"scan": self.scan, "pose": self.pose, "goal": self.goal}[role]
        waited = ""
        if role == "scan":  # a scan still in transit when the request came, or the first one after start-up
            cfg = self.config.scan
            wait_s = cfg.wait_s if self._scan_count_at_request > 0 else max(cfg.wait_s, cfg.first_wait_s)
            if wait_s > 0 and not latest.wait_newer(self._scan_count_at_request, wait_s):
                waited = f" (waited {wait_s:g} s for one after the request)"
        msg, _ = latest.snapshot()
        if msg is None:
            raise PlanRefused(f"{not_received(role, latest.topic, latest.type_name)}{waited}")
        if max_age_s > 0:
            age = (self._now_ns() - stamp_to_ns(msg.header.stamp)) / 1e9
            if age > max_age_s:
                raise PlanRefused(f"{INPUT_NAMES[role]} is too old: stamped {age:.2f} s ago, more than the "
                                  f"{max_age_s:g} s allowed ({latest.topic}){waited}")
        if role == "scan":
            self._scan_used = msg
        return msg

    def _box(self, kind: str):
        """The latest target box of ``kind`` unless deleted or older than target_boxes.max_age_s (then None)."""
        msg, _ = self.boxes[kind].snapshot()
        if msg is None or int(msg.action) == Marker.DELETE:
            return None
        max_age = self.config.target_boxes.max_age_s
        if max_age > 0 and (self._now_ns() - stamp_to_ns(msg.header.stamp)) / 1e9 > max_age:
            return None
        return msg

    def _joint_state(self):
        """The latest joint state and its age by receive time."""
        msg, received_ns = self.joints.snapshot()
        return msg, (self._now_ns() - received_ns) / 1e9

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
        self._scan_count_at_request, self._scan_used, self._request_ns = self.scan.count, None, self._now_ns()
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
        return self.session.prepare_request(kind, self._fresh, self._joint_state, self._box)

    def execute(self, prepared: Prepared, start: float | None = None) -> PlanOutcome:
        """Plan, re-time, check and publish a prepared request (PlanRefused if no valid trajectory)."""
        start = time.perf_counter() if start is None else start
        executed = self.session.execute_request(prepared, joint_trajectory, self._publish, self._now_ns)
        if executed.refused:
            raise PlanRefused(executed.refused)
        result, timed = executed.result, executed.timed
        seconds = time.perf_counter() - start
        notes = "".join(f" | {n}" for n in (*prepared.notes, *self._scan_note()))
        message = f"{result.summary()} | {timed.duration:.1f} s trajectory published | request {seconds:.2f} s{notes}"
        return PlanOutcome(prepared.kind, True, message, seconds, result.timings.get("total", 0.0), timed.duration)

    def _scan_note(self) -> tuple[str, ...]:
        """Which scan the request planned on: its stamp and its age when the request came."""
        msg = self._scan_used
        if msg is None:
            return ()
        stamp_ns = stamp_to_ns(msg.header.stamp)
        age_s = (self._request_ns - stamp_ns) / 1e9
        return (f"scan stamped {stamp_ns // NS_PER_S}.{stamp_ns % NS_PER_S:09d} ({msg.width * msg.height} points, "
                f"{age_s:.2f} s old at the request)",)

    def _publish(self, executed: Executed) -> None:
        cfg = self.config
        self.trajectory_pub.publish(executed.messages["whole-body"])
        if cfg.output.publish_split:
            self.arm_pub.publish(executed.messages["arm"])
            self.base_pub.publish(executed.messages["base"])
        self.markers_pub.publish(marker_array(executed.geometry, cfg.world_frame, self.get_clock().now().to_msg(),
                                              cfg.output.marker_lifetime_s))
