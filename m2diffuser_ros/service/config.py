"""Config dataclasses of the three nodes; each field is one ROS parameter (dotted for groups).

The planner node also declares ``planner.*`` (PlannerConfig, defaults from config/planner.yaml)
and ``scene.*`` (SceneConfig, defaults from config/scene.yaml); see ``params.py`` for the mapping.
Shipped values: config/planner_node.yaml, config/vicon_standin.yaml, config/scan_publisher.yaml.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..robot.timing import TimingConfig
from ..service.parameters import param
from .targets import BoxSegmentConfig, GraspTargetConfig

RELIABILITIES = ("best_effort", "reliable")
COMMAND_TYPES = ("twist", "twist_stamped")
STANDIN_MODES = ("trajectory", "velocity")
POSE_TYPES = ("odometry", "pose_stamped", "transform_stamped")
ARM_FALLBACKS = ("last_plan", "home")
SCAN_SOURCES = ("bundled", "synthetic", "file")
# The base pose of the bundled demo scan (m2diffuser_ros.scene.synthetic.DEMO_POSE): x, y, yaw.
DEMO_START = (1.0, 0.4, 0.3)


def _check_choice(owner: str, name: str, value: str, choices: tuple[str, ...]) -> None:
    if value not in choices:
        raise ValueError(f"{owner}.{name} must be one of {choices}, got {value!r}")


def _check_topic(owner: str, name: str, value: str) -> None:
    if not value or " " in value:
        raise ValueError(f"{owner}.{name} must be a non-empty topic name without spaces, got {value!r}")


@dataclass(frozen=True)
class ScanInput:
    """The labelled scan subscription."""

    topic: str = param("/scene/points", "sensor_msgs/PointCloud2 scan in the world frame: labelled (a uint32 'label' "
                                         "field) or bare x, y, z with the targets as boxes")
    reliability: str = param("reliable", "QoS reliability of the scan subscription: reliable (a scan of a few MB comes "
                                         "in many fragments, and a reliable reader gets lost ones sent again) or "
                                         "best_effort (only for a best-effort publisher: a scan with one fragment lost "
                                         "is lost whole)")
    depth: int = param(1, "QoS history depth of the scan subscription (only the latest scan is kept)")
    max_age_s: float = param(5.0, "refuse to plan on a scan whose header stamp is older than this (s); 0 disables")
    wait_s: float = param(0.5, "a request waits up to this long for a scan that arrives after it (one still in transit "
                               "when the request comes, or the stream's next), then plans on the latest; 0: no wait")
    first_wait_s: float = param(3.0, "before the node's first scan (DDS still matching the publisher after start-up), "
                                     "a request waits up to this long for it (s)")

    def __post_init__(self):
        _check_topic("scan", "topic", self.topic)
        _check_choice("scan", "reliability", self.reliability, RELIABILITIES)
        if self.depth < 1 or min(self.max_age_s, self.wait_s, self.first_wait_s) < 0:
            raise ValueError(f"scan.depth must be >= 1, scan.max_age_s, wait_s and first_wait_s >= 0, got {self.depth}, "
                             f"{self.max_age_s}, {self.wait_s}, {self.first_wait_s}")


@dataclass(frozen=True)
class PoseInput:
    """The base pose from motion capture."""

    topic: str = param("/vicon/robot/odom", "base pose topic (the motion-capture system or vicon_standin)")
    type: str = param("odometry", "message type on pose.topic: odometry (nav_msgs/Odometry), pose_stamped or "
                                  "transform_stamped (geometry_msgs)")
    reliability: str = param("best_effort", "QoS reliability of the pose subscription: best_effort or reliable")
    depth: int = param(5, "QoS history depth of the pose subscription")
    max_age_s: float = param(0.5, "refuse to plan on a base pose whose header stamp is older than this (s); 0 disables")

    def __post_init__(self):
        _check_topic("pose", "topic", self.topic)
        _check_choice("pose", "type", self.type, POSE_TYPES)
        _check_choice("pose", "reliability", self.reliability, RELIABILITIES)
        if self.depth < 1 or self.max_age_s < 0:
            raise ValueError(f"pose.depth must be >= 1 and pose.max_age_s >= 0, got {self.depth}, {self.max_age_s}")


@dataclass(frozen=True)
class ArmStateInput:
    """Where the arm's current configuration (joint_1..7) comes from."""

    topic: str = param("/joint_states", "sensor_msgs/JointState of the arm (joint_1..7 by name)")
    max_age_s: float = param(1.0, "joint states older than this (s) are not used; 0: any age")
    fallback: str = param("last_plan", "without fresh joint states: last_plan (the arm is where the last published "
                                       "plan ended, else home) or home (always the home posture)")

    def __post_init__(self):
        _check_topic("arm_state", "topic", self.topic)
        _check_choice("arm_state", "fallback", self.fallback, ARM_FALLBACKS)
        if self.max_age_s < 0:
            raise ValueError(f"arm_state.max_age_s must be >= 0, got {self.max_age_s}")


@dataclass(frozen=True)
class TargetBoxInputs:
    """Targets given as boxes (visualization_msgs/Marker CUBE, e.g. a detector's), for scans without labels."""

    grasp_topic: str = param("~/target_box", "the grasp target's box: the object standing in it (label 1), segmented "
                                             "from the scan")
    place_topic: str = param("~/place_box", "the placement area's box: the support's surface inside it (label 2)")
    margin_m: float = param(0.01, "the boxes grow by this much on every side before taking points (m)")
    support_clearance_m: float = param(0.01, "grasp target: points less than this above the surface the box stands "
                                             "on are that surface, not the object (m)")
    max_age_s: float = param(0.0, "boxes whose header stamp is older than this (s) are ignored; 0: any age")
    segmentation: BoxSegmentConfig = field(default_factory=BoxSegmentConfig)

    def __post_init__(self):
        _check_topic("target_boxes", "grasp_topic", self.grasp_topic)
        _check_topic("target_boxes", "place_topic", self.place_topic)
        if min(self.margin_m, self.support_clearance_m, self.max_age_s) < 0:
            raise ValueError(f"target_boxes needs margin_m, support_clearance_m, max_age_s >= 0, got {self}")


@dataclass(frozen=True)
class Outputs:
    """Published topics."""

    trajectory_topic: str = param("~/trajectory", "whole-body trajectory_msgs/JointTrajectory (transient local), "
                                                  "base joints in the world frame")
    arm_topic: str = param("/arm_controller/joint_trajectory", "arm part (joint_1..7) for joint_trajectory_controller")
    base_topic: str = param("/base_controller/joint_trajectory", "base part (base_x, base_y, base_theta in the world "
                                                                  "frame) for joint_trajectory_controller")
    publish_split: bool = param(True, "also publish the arm and base parts on arm_topic and base_topic")
    start_delay_s: float = param(0.5, "every trajectory of a plan is stamped to start this long after it is published "
                                      "(s), the arm's and the base's alike, so that both controllers start together; "
                                      "0: a zero stamp (each starts on receipt)")
    markers_topic: str = param("~/markers", "visualization_msgs/MarkerArray: end-effector path, collision spheres")
    marker_lifetime_s: float = param(0.0, "marker lifetime (s); 0: until the next plan replaces them")

    def __post_init__(self):
        for name in ("trajectory_topic", "arm_topic", "base_topic", "markers_topic"):
            _check_topic("output", name, getattr(self, name))
        if self.start_delay_s < 0:
            raise ValueError(f"output.start_delay_s must be >= 0, got {self.start_delay_s}")
        if self.marker_lifetime_s < 0:
            raise ValueError(f"output.marker_lifetime_s must be >= 0, got {self.marker_lifetime_s}")


@dataclass(frozen=True)
class PlannerNodeConfig:
    """planner_node: services ~/plan_grasp, ~/plan_place, ~/plan_goal, ~/release (std_srvs/Trigger)."""

    checkpoint: str = param("models/m2diffuser_cpu", "diffusion model checkpoint folder; a relative path is looked "
                                                      "up in the working directory, the source tree and "
                                                      "share/m2diffuser_ros")
    warmup: bool = param(True, "run one plan on a synthetic scene at start-up so the first request is not slow")
    world_frame: str = param("world", "frame of the scan and parent frame of the base pose")
    base_frame: str = param("base_link", "the robot base frame (child frame of the base pose)")
    goal_topic: str = param("~/goal_pose", "geometry_msgs/PoseStamped TCP goal for plan_goal (world or base frame)")
    sampling_seed: int = param(0, "seed of the model-input point sampling (the planner's own seed is planner.seed)")
    reseed: bool = param(True, "request k (0, 1, ...) samples with seed planner.seed + k, so a retry draws new "
                               "candidates; false: every request uses planner.seed")
    scan: ScanInput = field(default_factory=ScanInput)
    pose: PoseInput = field(default_factory=PoseInput)
    arm_state: ArmStateInput = field(default_factory=ArmStateInput)
    target_boxes: TargetBoxInputs = field(default_factory=TargetBoxInputs)
    output: Outputs = field(default_factory=Outputs)
    timing: TimingConfig = field(default_factory=TimingConfig)
    grasp: GraspTargetConfig = field(default_factory=GraspTargetConfig)

    def __post_init__(self):
        if not self.checkpoint:
            raise ValueError("checkpoint must name the model folder (the shipped one is models/m2diffuser_cpu)")
        if not self.world_frame or not self.base_frame or self.world_frame == self.base_frame:
            raise ValueError(f"world_frame and base_frame must be distinct names, got {self.world_frame!r}, "
                             f"{self.base_frame!r}")
        _check_topic("planner_node", "goal_topic", self.goal_topic)


@dataclass(frozen=True)
class BaseFollowerConfig:
    """base_follower: velocity commands that follow the plan's base trajectory, closed by motion capture."""

    trajectory_topic: str = param("/base_controller/joint_trajectory", "JointTrajectory of base_x, base_y, base_theta "
                                                                        "(world frame), as planner_node publishes it")
    pose: PoseInput = field(default_factory=lambda: PoseInput(max_age_s=0.1))  # stops on a pose older than max_age_s
    cmd_topic: str = param("/cmd_vel", "velocity command topic (the base driver's)")
    command_type: str = param("twist", "twist (geometry_msgs/Twist) or twist_stamped (geometry_msgs/TwistStamped, "
                                       "as Jazzy's ros2_control drivers take)")
    base_frame: str = param("base_link", "frame of the velocity commands (TwistStamped header)")
    rate_hz: float = param(50.0, "command rate (Hz)")
    status_topic: str = param("~/status", "diagnostic_msgs/DiagnosticStatus: state, reason, progress, tracking error")
    status_rate_hz: float = param(10.0, "status rate (Hz)")
    max_linear_speed: float = param(1.3, "per body axis x and y (m/s); default: the Dingo-O's")
    max_linear_accel: float = param(0.6, "per body axis x and y (m/s^2); default: the Dingo-O's")
    max_angular_speed: float = param(4.0, "yaw rate (rad/s); default: the Dingo-O's")
    max_angular_accel: float = param(2.0, "yaw acceleration (rad/s^2); default: the Dingo-O's")
    kp_linear: float = param(2.0, "feedback gain on the position error (1/s)")
    kp_angular: float = param(2.0, "feedback gain on the yaw error (1/s)")
    max_tracking_error_m: float = param(0.25, "stop when the position error exceeds this while following (m)")
    max_tracking_error_rad: float = param(0.5, "stop when the yaw error exceeds this while following (rad)")
    hold_tolerance_m: float = param(0.004, "at the end: a filtered position error within this holds the base with "
                                           "zero commands (m)")
    hold_tolerance_rad: float = param(0.005, "at the end: a filtered yaw error within this holds with zero commands (rad)")
    hold_drift_m: float = param(0.008, "at the end: only a filtered position error beyond this is a drift that the "
                                       "follower corrects again (m; hysteresis above hold_tolerance_m)")
    hold_drift_rad: float = param(0.01, "at the end: only a filtered yaw error beyond this is corrected again (rad)")
    hold_filter_s: float = param(0.5, "at the end: time constant of the low-pass filter on the error to the final pose "
                                      "(s); 0.5 s turns 5 mm / 0.3 deg motion-capture noise into about 1 mm / 0.05 deg")
    hold_max_linear_speed: float = param(0.005, "at the end: the most (vx, vy) speed of a correction (m/s)")
    hold_max_angular_speed: float = param(0.02, "at the end: the most yaw rate of a correction (rad/s)")

    def __post_init__(self):
        for name in ("trajectory_topic", "cmd_topic", "status_topic"):
            _check_topic("base_follower", name, getattr(self, name))
        _check_choice("base_follower", "command_type", self.command_type, COMMAND_TYPES)
        positive = ("rate_hz", "status_rate_hz", "max_linear_speed", "max_linear_accel", "max_angular_speed",
                    "max_angular_accel", "max_tracking_error_m", "max_tracking_error_rad")
        bad = [n for n in positive if not getattr(self, n) > 0] + ([] if self.pose.max_age_s > 0 else ["pose.max_age_s"])
        if bad or min(self.kp_linear, self.kp_angular, self.hold_tolerance_m, self.hold_tolerance_rad,
                      self.hold_filter_s, self.hold_max_linear_speed, self.hold_max_angular_speed) < 0:
            raise ValueError(f"base_follower needs {', '.join(positive)} > 0 and the gains, tolerances, hold_filter_s "
                             f"and hold speeds >= 0 (bad: {bad or 'a gain, tolerance or hold setting'})")
        if self.hold_drift_m < self.hold_tolerance_m or self.hold_drift_rad < self.hold_tolerance_rad:
            raise ValueError(f"base_follower needs hold_drift_m >= hold_tolerance_m and hold_drift_rad >= "
                             f"hold_tolerance_rad (the hysteresis), got {self.hold_drift_m} < {self.hold_tolerance_m} "
                             f"or {self.hold_drift_rad} < {self.hold_tolerance_rad}")

    def limits(self):
        """The controller's FollowerLimits."""
        from .base_follower import FollowerLimits

        names = [f for f in FollowerLimits.__dataclass_fields__ if f != "max_pose_age_s"]
        return FollowerLimits(max_pose_age_s=self.pose.max_age_s, **{f: getattr(self, f) for f in names})


@dataclass(frozen=True)
class ViconStandinConfig:
    """vicon_standin: the motion-capture stand-in, a simulated base following base trajectories (mode
    trajectory) or driven by velocity commands (mode velocity, with base_follower)."""

    odom_topic: str = param("/vicon/robot/odom", "nav_msgs/Odometry of the base pose")
    rate_hz: float = param(50.0, "publishing rate (Hz)")
    reliability: str = param("reliable", "QoS reliability of the published pose: reliable or best_effort")
    frame_id: str = param("world", "the motion-capture (world) frame")
    child_frame_id: str = param("base_link", "the tracked body: the robot base")
    initial_pose: tuple[float, ...] = param(DEMO_START, "start pose x, y (m), yaw (rad); default: the bundled scan's")
    trajectory_topic: str = param("/base_controller/joint_trajectory", "JointTrajectory whose base_x, base_y, "
                                                                        "base_theta (world frame) the base follows")
    playback_rate: float = param(1.0, "speed of following a trajectory relative to its time_from_start (tests: >1)")
    mode: str = param("trajectory", "trajectory (the base moves as the base trajectories say) or velocity (a "
                                    "holonomic base driven by velocity commands on cmd_topic)")
    cmd_topic: str = param("/cmd_vel", "velocity commands in the base frame (mode velocity)")
    command_type: str = param("twist", "twist or twist_stamped (mode velocity)")
    command_latency_s: float = param(0.0, "actuation delay of the velocity commands (s, mode velocity)")
    velocity_lag_s: float = param(0.0, "time constant of the base's first-order response to commands (s, mode velocity)")
    command_timeout_s: float = param(0.25, "the base stops when the last command is older than this (s, mode velocity; "
                                           "the Dingo-O driver's cmd_vel_timeout)")
    position_noise_m: float = param(0.0, "standard deviation of Gaussian noise on x and y (m)")
    yaw_noise_rad: float = param(0.0, "standard deviation of Gaussian noise on yaw (rad)")
    latency_s: float = param(0.0, "each message reports the state this long ago, stamped then (s)")
    seed: int = param(0, "noise seed")
    publish_transform: bool = param(False, "also publish geometry_msgs/TransformStamped on transform_topic")
    transform_topic: str = param("/vicon/robot/transform", "TransformStamped topic (as vicon_bridge-style drivers)")
    publish_tf: bool = param(False, "also broadcast world -> base_link on /tf (needs tf2_msgs installed)")

    def __post_init__(self):
        for name in ("odom_topic", "trajectory_topic", "transform_topic", "cmd_topic"):
            _check_topic("vicon_standin", name, getattr(self, name))
        _check_choice("vicon_standin", "mode", self.mode, STANDIN_MODES)
        _check_choice("vicon_standin", "command_type", self.command_type, COMMAND_TYPES)
        if min(self.command_latency_s, self.velocity_lag_s) < 0 or not self.command_timeout_s > 0:
            raise ValueError("command_latency_s and velocity_lag_s must be >= 0, command_timeout_s > 0")
        _check_choice("vicon_standin", "reliability", self.reliability, RELIABILITIES)
        if len(self.initial_pose) != 3:
            raise ValueError(f"initial_pose must be [x, y, yaw], got {self.initial_pose}")
        if not (self.rate_hz > 0 and self.playback_rate > 0):
            raise ValueError(f"rate_hz and playback_rate must be > 0, got {self.rate_hz}, {self.playback_rate}")
        if min(self.position_noise_m, self.yaw_noise_rad, self.latency_s) < 0:
            raise ValueError("position_noise_m, yaw_noise_rad and latency_s must be >= 0")


@dataclass(frozen=True)
class ScanPublisherConfig:
    """scan_publisher: a labelled PointCloud2 of a bundled or generated scene, in the world frame."""

    topic: str = param("/scene/points", "sensor_msgs/PointCloud2 output topic")
    rate_hz: float = param(1.0, "publishing rate (Hz)")
    reliability: str = param("reliable", "QoS reliability: reliable (matches every subscriber) or best_effort")
    source: str = param("bundled", "bundled (the demo scan in m2diffuser_ros/assets), synthetic (the same room "
                                   "generated with n_points and seed) or file (a PointCloud2 .npz at path)")
    path: str = param("", "PointCloud2 .npz file for source = file")
    n_points: int = param(0, "synthetic: about this many points (0: the nominal density)")
    seed: int = param(0, "synthetic: sampling seed")
    frame_id: str = param("", "override the cloud's frame id ('' keeps the source's, 'world' for the bundled scan)")
    restamp: bool = param(True, "stamp each message with the current time (False: keep the source's stamp)")
    labels: bool = param(True, "publish the label field; false: x, y, z only, as a depth camera or lidar gives them "
                               "(the targets then come as boxes)")

    def __post_init__(self):
        _check_topic("scan_publisher", "topic", self.topic)
        _check_choice("scan_publisher", "reliability", self.reliability, RELIABILITIES)
        _check_choice("scan_publisher", "source", self.source, SCAN_SOURCES)
        if not self.rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, got {self.rate_hz}")
        if self.source == "file" and not self.path:
            raise ValueError("source 'file' needs path")
        if self.n_points < 0:
            raise ValueError(f"n_points must be >= 0, got {self.n_points}")
