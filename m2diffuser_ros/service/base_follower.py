"""Following a base trajectory with velocity commands, closed by motion capture (no rclpy).

The planner publishes the base part of a plan as a JointTrajectory of ``base_x, base_y, base_theta``
in the world frame; a holonomic base (Clearpath Dingo-O) takes body-frame velocity commands.
``BaseFollower`` turns one into the other at a fixed rate:

    v_world = v_ref(t) + K (p_ref(t_m) - p_m)          p_m: the latest motion-capture pose, stamped t_m
    v_base  = R(yaw_m)ᵀ v_world                         (yaw rate likewise, with the yaw error wrapped)

The reference is the trajectory's cubic Hermite spline through its positions and velocities (as
joint_trajectory_controller interpolates), started at the message's header stamp (on receipt when
it is zero). The error is taken at the pose's own stamp, so a motion-capture latency delays the
correction but does not bias it. Commands keep the velocity and acceleration limits per axis.

After the last point the follower holds the final pose without chasing the motion capture's noise:
the error to the final pose is low-pass filtered (time constant ``hold_filter_s``, per pose sample),
and a hysteresis on the filtered error decides between two states. ``holding`` commands exactly zero;
it turns to ``correcting`` only when the filtered error exceeds ``hold_drift_m`` / ``hold_drift_rad``
(a real drift, not noise). ``correcting`` drives the filtered error back with the feedback gains, at
most ``hold_max_linear_speed`` / ``hold_max_angular_speed``, until it is within ``hold_tolerance_m`` /
``hold_tolerance_rad``, then holds again. At the end a slow-down towards zero is taken at once, not
acceleration-limited, so the commands after the end never exceed the hold's speed limits.

It stops (zero velocity, a reason) when the pose is older than ``max_pose_age_s``, when the tracking
error exceeds its limits, or when told to; a new trajectory replaces the old one and is followed
from its own start.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..units import NS_PER_S
from .base_motion import BASE_NAMES
from .trajectory import check_joint_trajectory, trajectory_arrays

IDLE, WAITING, FOLLOWING, HOLDING, CORRECTING, STOPPED = "idle", "waiting", "following", "holding", "correcting", "stopped"
AT_END = (HOLDING, CORRECTING)


def wrap_angle(a):
    """Angles into [-pi, pi)."""
    return (np.asarray(a) + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class FollowerLimits:
    """Velocity and acceleration limits of the base and the feedback gains (the node's parameters)."""

    max_linear_speed: float = 1.3      # m/s per axis (Dingo-O: dingo_control's omni limits)
    max_linear_accel: float = 0.6      # m/s²
    max_angular_speed: float = 4.0     # rad/s
    max_angular_accel: float = 2.0     # rad/s²
    kp_linear: float = 2.0             # 1/s
    kp_angular: float = 2.0            # 1/s
    max_pose_age_s: float = 0.1
    max_tracking_error_m: float = 0.25
    max_tracking_error_rad: float = 0.5
    # at the end (see the module doc): a filtered error within the tolerance holds (zero command), one
    # beyond the drift threshold corrects, slowly; 5 mm / 0.3 deg motion-capture noise filters to ~1 mm / 0.05 deg
    hold_tolerance_m: float = 0.004
    hold_tolerance_rad: float = 0.005
    hold_drift_m: float = 0.008
    hold_drift_rad: float = 0.01
    hold_filter_s: float = 0.5         # time constant of the error filter at the end (s)
    hold_max_linear_speed: float = 0.005   # m/s, the norm of (vx, vy) while correcting
    hold_max_angular_speed: float = 0.02   # rad/s while correcting


class TrajectoryRefused(ValueError):
    """A base trajectory the follower will not follow; the message says why."""


@dataclass(frozen=True)
class BaseTrajectory:
    """Times (P,) s from ``start_ns``, world poses (P, 3) (yaw unwrapped) and velocities (P, 3)."""

    start_ns: int
    times: np.ndarray
    poses: np.ndarray
    velocities: np.ndarray

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    @classmethod
    def from_message(cls, msg, received_ns: int) -> BaseTrajectory:
        """The base joints of a JointTrajectory; TrajectoryRefused names what is wrong with it."""
        names = list(msg.joint_names)
        missing = [n for n in BASE_NAMES if n not in names]
        if missing:
            raise TrajectoryRefused(f"the trajectory lacks the base joints {missing} (it has {names})")
        problems = [p for p in check_joint_trajectory(msg, require_velocities=False) if "joint_names" not in p]
        if problems:
            raise TrajectoryRefused("; ".join(problems))
        _, times, positions, velocities = trajectory_arrays(msg)
        cols = [names.index(n) for n in BASE_NAMES]
        poses = positions[:, cols].copy()
        poses[:, 2] = np.unwrap(poses[:, 2])
        vel = velocities[:, cols]
        if len(times) > 1 and not np.isfinite(vel).all():  # no velocities given: the slopes of the path
            vel = np.gradient(poses, times, axis=0)
        stamp = int(msg.header.stamp.sec) * NS_PER_S + int(msg.header.stamp.nanosec)
        return cls(stamp or int(received_ns), times, poses, np.nan_to_num(vel))

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """(pose (3,), velocity (3,)) at t s after the start: the cubic Hermite spline, at rest outside."""
        times = self.times
        if t <= 0 or len(times) == 1:
            return self.poses[0].copy(), np.zeros(3)
        if t >= times[-1]:
            return self.poses[-1].copy(), np.zeros(3)
        k = int(np.searchsorted(times, t, side="right") - 1)
        h = times[k + 1] - times[k]
        s = (t - times[k]) / h
        p0, p1, v0, v1 = self.poses[k], self.poses[k + 1], self.velocities[k] * h, self.velocities[k + 1] * h
        h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
        pose = h00 * p0 + h10 * v0 + h01 * p1 + h11 * v1
        velocity = ((6 * s**2 - 6 * s) * p0 + (3 * s**2 - 4 * s + 1) * v0 + (-6 * s**2 + 6 * s) * p1
                    + (3 * s**2 - 2 * s) * v1) / h
        return pose, velocity


@dataclass(frozen=True)
class Command:
    """One control step: body-frame velocity (vx, vy, wz) and the follower's state at it."""

    velocity: np.ndarray
    state: str
    reason: str
    progress: float
    position_error_m: float
    yaw_error_rad: float


class BaseFollower:
    """The controller of the module doc; ``step(now_ns)`` gives the command of one control period."""

    def __init__(self, limits: FollowerLimits | None = None):
        self.limits = limits or FollowerLimits()
        self.trajectory: BaseTrajectory | None = None
        self.pose: np.ndarray | None = None   # (x, y, yaw) world
        self.pose_ns = 0
        self.state, self.reason = IDLE, "no trajectory yet"
        self.last = np.zeros(3)               # the last command (body frame), for the acceleration limit
        self.last_ns: int | None = None
        self.max_position_error_m = 0.0
        self.max_yaw_error_rad = 0.0
        self.hold_error: np.ndarray | None = None  # the filtered error (x, y, yaw) to the final pose, at the end
        self._hold_pose_ns = 0
        self.corrections = 0                  # turns from holding to correcting since the trajectory came

    def follow(self, trajectory: BaseTrajectory) -> str:
        """Start following ``trajectory`` (from its own start); returns what happened, for the log."""
        replaced = self.trajectory is not None and self.state in (WAITING, FOLLOWING, *AT_END)
        self.trajectory = trajectory
        self.state, self.reason = WAITING, "waiting for the trajectory's start stamp"
        self.hold_error, self.corrections = None, 0
        self.max_position_error_m = self.max_yaw_error_rad = 0.0
        return "a new trajectory replaces the one being followed" if replaced else "following a new trajectory"

    def update_pose(self, x: float, y: float, yaw: float, stamp_ns: int) -> None:
        pose = np.array([x, y, yaw], dtype=np.float64)
        if not np.isfinite(pose).all():
            raise ValueError(f"the base pose is not finite: {pose.tolist()}")
        self.pose, self.pose_ns = pose, int(stamp_ns)

    def stop(self, reason: str) -> None:
        """Zero velocity from now on, until a new trajectory comes."""
        self.state, self.reason = STOPPED, reason
        self.last = np.zeros(3)

    def _stale(self, now_ns: int) -> str:
        if self.pose is None:
            return "no motion-capture pose received"
        age = (now_ns - self.pose_ns) / NS_PER_S
        if age > self.limits.max_pose_age_s:
            return f"the motion-capture pose is {age * 1e3:.0f} ms old (limit {self.limits.max_pose_age_s * 1e3:.0f} ms)"
        return ""

    def step(self, now_ns: int) -> Command:
        """The command for time ``now_ns`` (velocity and acceleration limited against the previous one)."""
        dt = 0.0 if self.last_ns is None else max(0.0, (now_ns - self.last_ns) / NS_PER_S)
        self.last_ns = now_ns
        traj, lim = self.trajectory, self.limits
        if self.state in (IDLE, STOPPED) or traj is None:
            return self._command(np.zeros(3), 0.0, 0.0, 0.0)
        stale = self._stale(now_ns)
        if stale:
            self.stop(stale)
            return self._command(np.zeros(3), 0.0, 0.0, self._progress(now_ns))
        t_now = (now_ns - traj.start_ns) / NS_PER_S
        if t_now < 0:
            self.state, self.reason = WAITING, f"starting in {-t_now:.2f} s (the trajectory's start stamp)"
            return self._command(np.zeros(3), 0.0, 0.0, 0.0)
        if t_now >= traj.duration_s:
            return self._hold(traj, now_ns, dt)
        ref_at_pose, _ = traj.sample((self.pose_ns - traj.start_ns) / NS_PER_S)
        _, v_ref = traj.sample(t_now)
        error = ref_at_pose - self.pose
        error[2] = float(wrap_angle(error[2]))
        e_pos, e_yaw = float(np.hypot(error[0], error[1])), abs(float(error[2]))
        self.max_position_error_m = max(self.max_position_error_m, e_pos)
        self.max_yaw_error_rad = max(self.max_yaw_error_rad, e_yaw)
        if e_pos > lim.max_tracking_error_m or e_yaw > lim.max_tracking_error_rad:
            self.stop(f"tracking error {e_pos * 100:.1f} cm / {math.degrees(e_yaw):.1f} deg exceeds "
                      f"{lim.max_tracking_error_m * 100:.1f} cm / {math.degrees(lim.max_tracking_error_rad):.1f} deg")
            return self._command(np.zeros(3), e_pos, e_yaw, self._progress(now_ns))
        self.state, self.reason = FOLLOWING, ""
        v_world = v_ref + np.array([lim.kp_linear, lim.kp_linear, lim.kp_angular]) * error
        return self._command(self._limited(self._to_body(v_world), dt), e_pos, e_yaw, self._progress(now_ns))

    def _filtered_end_error(self, traj: BaseTrajectory) -> np.ndarray:
        """The error (x, y, yaw) to the final pose, low-pass filtered over the pose samples (one update per sample)."""
        error = traj.poses[-1] - self.pose
        error[2] = float(wrap_angle(error[2]))
        if self.hold_error is None:
            self.hold_error, self._hold_pose_ns = error, self.pose_ns
        elif self.pose_ns > self._hold_pose_ns:
            tau = self.limits.hold_filter_s
            alpha = 1.0 if tau <= 0 else 1.0 - math.exp(-(self.pose_ns - self._hold_pose_ns) / NS_PER_S / tau)
            delta = error - self.hold_error
            delta[2] = float(wrap_angle(delta[2]))
            self.hold_error = self.hold_error + alpha * delta
            self._hold_pose_ns = self.pose_ns
        return self.hold_error

    def _hold(self, traj: BaseTrajectory, now_ns: int, dt: float) -> Command:
        """After the end: zero within the tolerance, a slow correction beyond the drift threshold (hysteresis)."""
        lim = self.limits
        error = self._filtered_end_error(traj).copy()
        e_pos, e_yaw = float(np.hypot(error[0], error[1])), abs(float(error[2]))
        within = e_pos <= lim.hold_tolerance_m and e_yaw <= lim.hold_tolerance_rad
        drifted = e_pos > lim.hold_drift_m or e_yaw > lim.hold_drift_rad
        if self.state not in AT_END:  # the end just came: hold if already there, else correct
            self.state = HOLDING if within else CORRECTING
        elif self.state == HOLDING and drifted:
            self.state = CORRECTING
            self.corrections += 1
        elif self.state == CORRECTING and within:
            self.state = HOLDING
        text = f"{e_pos * 100:.1f} cm / {math.degrees(e_yaw):.2f} deg (filtered)"
        if self.state == HOLDING:
            self.reason = f"at the trajectory's end, holding its last pose: {text}, zero command"
            return self._command(np.zeros(3), e_pos, e_yaw, 1.0)
        self.reason = f"at the trajectory's end, correcting a drift of {text}"
        if e_pos <= lim.hold_tolerance_m:
            error[:2] = 0.0
        if e_yaw <= lim.hold_tolerance_rad:
            error[2] = 0.0
        v_world = np.array([lim.kp_linear, lim.kp_linear, lim.kp_angular]) * error
        speed = float(np.hypot(v_world[0], v_world[1]))
        if speed > lim.hold_max_linear_speed:
            v_world[:2] *= lim.hold_max_linear_speed / speed
        v_world[2] = float(np.clip(v_world[2], -lim.hold_max_angular_speed, lim.hold_max_angular_speed))
        return self._command(self._limited(self._to_body(v_world), dt, brake=True), e_pos, e_yaw, 1.0)

    def _to_body(self, v_world: np.ndarray) -> np.ndarray:
        c, s = math.cos(self.pose[2]), math.sin(self.pose[2])
        return np.array([c * v_world[0] + s * v_world[1], -s * v_world[0] + c * v_world[1], v_world[2]])

    def _limited(self, v: np.ndarray, dt: float, brake: bool = False) -> np.ndarray:
        """``v`` within the speed limits and, against the last command, the acceleration limits; with ``brake``
        (at the end) a slow-down towards zero is taken at once (the hold's speed limit is a fraction of a cm/s)."""
        lim = self.limits
        vmax = np.array([lim.max_linear_speed, lim.max_linear_speed, lim.max_angular_speed])
        amax = np.array([lim.max_linear_accel, lim.max_linear_accel, lim.max_angular_accel])
        v = np.clip(v, -vmax, vmax)
        if dt > 0:
            lo, hi = self.last - amax * dt, self.last + amax * dt
            if brake:
                lo, hi = np.minimum(lo, np.minimum(self.last, 0.0)), np.maximum(hi, np.maximum(self.last, 0.0))
            v = np.clip(v, lo, hi)
        return v

    def _progress(self, now_ns: int) -> float:
        traj = self.trajectory
        if traj is None or traj.duration_s <= 0:
            return 1.0 if traj is not None else 0.0
        return float(np.clip((now_ns - traj.start_ns) / NS_PER_S / traj.duration_s, 0.0, 1.0))

    def _command(self, v: np.ndarray, e_pos: float, e_yaw: float, progress: float) -> Command:
        self.last = v
        return Command(v, self.state, self.reason, progress, e_pos, e_yaw)
