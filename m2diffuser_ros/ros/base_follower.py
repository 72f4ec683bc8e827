"""base_follower: drives a holonomic base along the plan's base trajectory with velocity commands.

Subscribes to the base JointTrajectory (base_x, base_y, base_theta in the world frame; the base part
planner_node publishes) and to the motion-capture pose (Odometry, PoseStamped or TransformStamped),
and publishes body-frame Twist / TwistStamped commands at ``rate_hz`` on ``cmd_topic``. The control
law, the limits and the stop conditions are ``m2diffuser_ros.service.base_follower``'s; this node adds
the topics, the ~/stop service (std_srvs/Trigger), the status (diagnostic_msgs/DiagnosticStatus: the
state, ``holding`` or ``correcting`` after the trajectory's end, with the hold's correction count) and
a record of its command periods (``periods_s``, for the loop-jitter benchmark).

The command loop is a thread of its own on absolute deadlines (start + k / rate_hz, wall clock), not an
executor timer: a busy executor (a plan being prepared, a scan arriving) then never delays a command, and
a late period does not shift the ones after it. Commands are stamped with the node's clock.
"""

from __future__ import annotations

import collections
import threading
import time

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TransformStamped, Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory

from ..scene.pose import planar_pose_from_message
from ..service.base_follower import STOPPED, BaseFollower, BaseTrajectory, TrajectoryRefused
from ..service.config import BaseFollowerConfig
from ..units import NS_PER_S, stamp_to_ns
from . import params
from .qos import command_qos, stream_qos

POSE_MESSAGES = {"odometry": Odometry, "pose_stamped": PoseStamped, "transform_stamped": TransformStamped}
LEVELS = {"idle": DiagnosticStatus.OK, "waiting": DiagnosticStatus.OK, "following": DiagnosticStatus.OK,
          "holding": DiagnosticStatus.OK, "correcting": DiagnosticStatus.OK, "stopped": DiagnosticStatus.WARN}


class BaseFollowerNode(Node):
    """The follower's topics, timer and service around one ``BaseFollower``."""

    def __init__(self, node_name: str = "base_follower", **node_kwargs):
        super().__init__(node_name, **node_kwargs)
        cfg = self.config = params.declare_config(self, BaseFollowerConfig)
        self.follower = BaseFollower(cfg.limits())
        self._lock = threading.Lock()
        self.periods_s: collections.deque = collections.deque(maxlen=100_000)
        self._last_tick_ns: int | None = None
        self.commands: collections.deque = collections.deque(maxlen=10_000)  # (time ns, vx, vy, wz)
        self.refusals: list[str] = []
        stamped = cfg.command_type == "twist_stamped"
        self.cmd_pub = self.create_publisher(TwistStamped if stamped else Twist, cfg.cmd_topic, command_qos())
        self.status_pub = self.create_publisher(DiagnosticStatus, cfg.status_topic, 10)
        inputs = MutuallyExclusiveCallbackGroup()
        self.create_subscription(JointTrajectory, cfg.trajectory_topic, self._on_trajectory, command_qos(),
                                 callback_group=inputs)
        self.create_subscription(POSE_MESSAGES[cfg.pose.type], cfg.pose.topic, self._on_pose,
                                 stream_qos(cfg.pose.reliability, cfg.pose.depth), callback_group=inputs)
        self.create_service(Trigger, "~/stop", self._on_stop, callback_group=inputs)
        self.create_timer(1.0 / cfg.status_rate_hz, self._publish_status, callback_group=inputs)
        self._last_state = ""
        self._stopping = threading.Event()
        self._loop = threading.Thread(target=self._run_loop, name="base_follower_commands", daemon=True)
        self._loop.start()
        self.get_logger().info(f"following base trajectories on {self.resolve_topic_name(cfg.trajectory_topic)}, "
                               f"pose ({cfg.pose.type}) on {self.resolve_topic_name(cfg.pose.topic)}; "
                               f"{cfg.command_type} commands on {self.resolve_topic_name(cfg.cmd_topic)} at "
                               f"{cfg.rate_hz:g} Hz")

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    # ------------------------------------------------------------------ inputs
    def _on_trajectory(self, msg: JointTrajectory) -> None:
        try:
            trajectory = BaseTrajectory.from_message(msg, self._now_ns())
        except TrajectoryRefused as exc:
            reason = f"trajectory refused: {exc}"
            self.refusals.append(reason)
            self.get_logger().error(reason)
            return
        with self._lock:
            event = self.follower.follow(trajectory)
        wait = (trajectory.start_ns - self._now_ns()) / NS_PER_S
        start = f"starting in {wait:.2f} s" if wait > 0 else "starting now"
        self.get_logger().info(f"{event}: {trajectory.duration_s:.1f} s, {len(trajectory.times)} points, {start}")

    def _on_pose(self, msg) -> None:
        cfg = self.config
        try:
            pose = planar_pose_from_message(msg, 10.0, cfg.base_frame)
            with self._lock:
                self.follower.update_pose(pose.x, pose.y, pose.yaw, stamp_to_ns(msg.header.stamp))
        except ValueError as exc:
            reason = f"pose refused: {exc}"
            if not self.refusals or self.refusals[-1] != reason:
                self.get_logger().error(reason)
            self.refusals.append(reason)

    def _on_stop(self, request, response):
        with self._lock:
            self.follower.stop("stop requested (~/stop)")
        self._publish_command(0.0, 0.0, 0.0, self._now_ns())
        response.success, response.message = True, "stopped: zero velocity until the next trajectory"
        self.get_logger().warning("stop requested: zero velocity until the next trajectory")
        return response

    # ------------------------------------------------------------------ the command loop
    def _run_loop(self) -> None:
        period = 1.0 / self.config.rate_hz
        start = time.monotonic()
        k = 0
        while not self._stopping.is_set():
            k += 1
            delay = start + k * period - time.monotonic()
            if delay < -period:  # more than a period behind (the process was stalled): resynchronise
                start, k = time.monotonic(), 0
                continue
            if delay > 0 and self._stopping.wait(delay):
                break
            try:
                self._tick()
            except Exception as exc:  # the loop must survive a bad step; a stop is the safe outcome
                self.follower.stop(f"internal error in the command loop: {type(exc).__name__}: {exc}")
                self.get_logger().error(self.follower.reason)

    def destroy_node(self):
        self._stopping.set()
        self._loop.join(timeout=1.0)
        return super().destroy_node()

    def _tick(self) -> None:
        now = self._now_ns()
        if self._last_tick_ns is not None:
            self.periods_s.append((now - self._last_tick_ns) / NS_PER_S)
        self._last_tick_ns = now
        with self._lock:
            command = self.follower.step(now)
        self._publish_command(*command.velocity, now)
        if command.state != self._last_state:
            text = f"{command.state}" + (f": {command.reason}" if command.reason else "")
            if command.state == STOPPED:  # rclpy wants one severity per call site
                self.get_logger().warning(text)
            else:
                self.get_logger().info(text)
            self._last_state = command.state
        self.last_command = command

    def _publish_command(self, vx: float, vy: float, wz: float, now_ns: int) -> None:
        twist = Twist()
        twist.linear.x, twist.linear.y, twist.angular.z = float(vx), float(vy), float(wz)
        if self.config.command_type == "twist_stamped":
            msg = TwistStamped(twist=twist)
            msg.header.frame_id = self.config.base_frame
            msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, NS_PER_S)
        else:
            msg = twist
        self.cmd_pub.publish(msg)
        self.commands.append((now_ns, float(vx), float(vy), float(wz)))

    def _publish_status(self) -> None:
        command = getattr(self, "last_command", None)
        if command is None:
            return
        f = self.follower
        values = {"state": command.state, "reason": command.reason, "progress": f"{command.progress:.3f}",
                  "position_error_m": f"{command.position_error_m:.4f}", "yaw_error_rad": f"{command.yaw_error_rad:.4f}",
                  "max_position_error_m": f"{f.max_position_error_m:.4f}",
                  "max_yaw_error_rad": f"{f.max_yaw_error_rad:.4f}",
                  "hold_corrections": str(f.corrections),
                  "duration_s": f"{f.trajectory.duration_s:.3f}" if f.trajectory is not None else "0"}
        text = (f"{command.state} {command.progress * 100:.0f} %, error {command.position_error_m * 100:.1f} cm "
                f"(max {f.max_position_error_m * 100:.1f} cm)" + (f": {command.reason}" if command.reason else ""))
        self.status_pub.publish(DiagnosticStatus(level=LEVELS[command.state], name=self.get_fully_qualified_name(),
                                                 message=text, values=[KeyValue(key=k, value=v) for k, v in values.items()]))
