"""Simulated holonomic bases (no rclpy): ``SimulatedBase`` follows the base part of JointTrajectory messages,
``VelocityBase`` integrates body-frame velocity commands (see its docstring).

Each trajectory received becomes a motion starting at its start time (the receipt time when the
header stamp is zero, as a joint_trajectory_controller does); the base pose at any time is the
latest motion that started before it, linearly interpolated between points at ``playback_rate``
times the message's own timing. Joints the message lacks hold their value at the motion's start.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np

from ..units import NS_PER_S

BASE_NAMES = ("base_x", "base_y", "base_theta")


@dataclass(frozen=True)
class Motion:
    """Times (P,) in seconds from ``start_ns`` and base poses (P, 3) x, y, yaw (world)."""

    start_ns: int
    times: np.ndarray
    poses: np.ndarray

    @property
    def end_ns(self) -> int:
        return self.start_ns + int(self.times[-1] * NS_PER_S)


def base_columns(joint_names) -> dict[int, int]:
    """{base joint index (0 x, 1 y, 2 yaw): message column} for the base joints a message names."""
    names = list(joint_names)
    return {i: names.index(n) for i, n in enumerate(BASE_NAMES) if n in names}


class SimulatedBase:
    """Thread-safe base state: ``follow`` a trajectory, ``pose_at`` / ``velocity_at`` any time."""

    def __init__(self, initial_pose, playback_rate: float = 1.0, keep: int = 4):
        pose = np.asarray(initial_pose, dtype=np.float64)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"initial_pose must be finite (x, y, yaw), got {initial_pose}")
        if not playback_rate > 0:
            raise ValueError(f"playback_rate must be > 0, got {playback_rate}")
        self.initial_pose = pose
        self.playback_rate = float(playback_rate)
        self._motions: list[Motion] = []
        self._keep = keep
        self._lock = threading.Lock()
        self.followed = 0

    def follow(self, joint_names, times_s, positions, start_ns: int) -> bool:
        """Start following a trajectory (times (P,), positions (P, J) in the message's columns).

        Returns False (and changes nothing) when the message names no base joint or has no points.
        """
        cols = base_columns(joint_names)
        positions = np.asarray(positions, dtype=np.float64)
        if not cols or positions.ndim != 2 or len(positions) == 0:
            return False
        times = np.asarray(times_s, dtype=np.float64) / self.playback_rate
        poses = np.tile(self.pose_at(start_ns), (len(times), 1))
        for i, c in cols.items():
            poses[:, i] = positions[:, c]
        with self._lock:
            self._motions.append(Motion(int(start_ns), times, poses))
            self._motions = self._motions[-self._keep:]
            self.followed += 1
        return True

    def _motion_at(self, t_ns: int) -> Motion | None:
        with self._lock:
            for motion in reversed(self._motions):
                if motion.start_ns <= t_ns:
                    return motion
        return None

    def pose_at(self, t_ns: int) -> np.ndarray:
        """(x, y, yaw) at time t_ns (the initial pose before any motion)."""
        motion = self._motion_at(t_ns)
        if motion is None:
            return self.initial_pose.copy()
        t = (t_ns - motion.start_ns) / NS_PER_S
        return np.array([np.interp(t, motion.times, motion.poses[:, i]) for i in range(3)])

    def velocity_at(self, t_ns: int) -> np.ndarray:
        """World-frame (vx, vy, yaw rate) at t_ns: the slope of the segment being followed."""
        motion = self._motion_at(t_ns)
        if motion is None or len(motion.times) < 2:
            return np.zeros(3)
        t = (t_ns - motion.start_ns) / NS_PER_S
        if t >= motion.times[-1]:
            return np.zeros(3)
        k = int(np.clip(np.searchsorted(motion.times, t, side="right") - 1, 0, len(motion.times) - 2))
        dt = motion.times[k + 1] - motion.times[k]
        return (motion.poses[k + 1] - motion.poses[k]) / dt if dt > 0 else np.zeros(3)

    def moving(self, t_ns: int) -> bool:
        """Whether the base moves at t_ns, or will (a motion stamped to start later is pending)."""
        with self._lock:
            return any(t_ns < motion.end_ns for motion in self._motions)


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(w, x, y, z) of a rotation about z."""
    return math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)


class VelocityBase:
    """A holonomic base driven by body-frame velocity commands (vx, vy, wz), as a Dingo-O driver takes them.

    ``command`` queues a command at its receive time; ``advance(t_ns)`` integrates to t_ns: the command in
    force is the latest one received ``command_latency_s`` before (an actuation delay), dropped to zero
    when it is older than ``command_timeout_s`` (the driver's cmd_vel timeout); the velocity follows it
    with a first-order lag of time constant ``lag_s``. ``pose_at`` / ``velocity_at`` look back into the
    last ``history_s`` of the motion (for a motion-capture latency). Thread-safe.
    """

    def __init__(self, initial_pose, lag_s: float = 0.0, command_latency_s: float = 0.0,
                 command_timeout_s: float = 0.25, history_s: float = 2.0, start_ns: int = 0):
        pose = np.asarray(initial_pose, dtype=np.float64)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ValueError(f"initial_pose must be finite (x, y, yaw), got {initial_pose}")
        if min(lag_s, command_latency_s) < 0 or not command_timeout_s > 0:
            raise ValueError("lag_s and command_latency_s must be >= 0 and command_timeout_s > 0")
        self.lag_s, self.latency_ns = float(lag_s), int(command_latency_s * NS_PER_S)
        self.timeout_ns, self.history_ns = int(command_timeout_s * NS_PER_S), int(history_s * NS_PER_S)
        self._commands: list[tuple[int, np.ndarray]] = []
        self._history: list[tuple[int, np.ndarray, np.ndarray]] = [(int(start_ns), pose, np.zeros(3))]
        self._velocity = np.zeros(3)  # body frame
        self._lock = threading.Lock()
        self.commands = 0

    def command(self, velocity_body, received_ns: int) -> None:
        v = np.asarray(velocity_body, dtype=np.float64)
        if v.shape != (3,) or not np.isfinite(v).all():
            raise ValueError(f"a velocity command must be finite (vx, vy, wz), got {velocity_body}")
        with self._lock:
            self._commands.append((int(received_ns), v))
            self.commands += 1

    def _command_at(self, t_ns: int) -> np.ndarray:
        due = t_ns - self.latency_ns
        active = [(ns, v) for ns, v in self._commands if ns <= due]
        if len(active) > 1:
            self._commands = self._commands[len(active) - 1:]  # older ones can never be in force again
        if not active or due - active[-1][0] > self.timeout_ns:
            return np.zeros(3)
        return active[-1][1]

    def advance(self, t_ns: int, max_step_s: float = 0.002) -> np.ndarray:
        """Integrate to ``t_ns`` (a no-op for times not after the last one); returns the pose there."""
        with self._lock:
            t0, pose, _ = self._history[-1]
            if t_ns <= t0:
                return pose.copy()
            steps = max(1, math.ceil((t_ns - t0) / NS_PER_S / max_step_s))
            dt = (t_ns - t0) / NS_PER_S / steps
            pose, v = pose.copy(), self._velocity.copy()
            for k in range(steps):
                u = self._command_at(t0 + int(k * dt * NS_PER_S))  # the command in force over the substep
                v = u if self.lag_s == 0 else v + (u - v) * (1.0 - math.exp(-dt / self.lag_s))
                yaw = pose[2] + 0.5 * v[2] * dt
                c, s = math.cos(yaw), math.sin(yaw)
                pose += np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]]) * dt
            self._velocity = v
            c, s = math.cos(pose[2]), math.sin(pose[2])
            self._history.append((int(t_ns), pose.copy(), np.array([c * v[0] - s * v[1], s * v[0] + c * v[1], v[2]])))
            while len(self._history) > 2 and self._history[1][0] < t_ns - self.history_ns:
                self._history.pop(0)
            return pose

    def displace(self, delta) -> None:
        """Move the base by ``delta`` (x, y, yaw, world frame) at once, as a push would (tests of the hold)."""
        with self._lock:
            t, pose, velocity = self._history[-1]
            self._history.append((t + 1, pose + np.asarray(delta, dtype=np.float64), velocity))

    def _sample(self, t_ns: int) -> tuple[np.ndarray, np.ndarray]:
        with self._lock:
            history = list(self._history)
        times = np.array([h[0] for h in history], dtype=np.float64)
        k = int(np.clip(np.searchsorted(times, t_ns, side="right") - 1, 0, len(history) - 1))
        if k == len(history) - 1 or t_ns <= times[0]:
            return history[k][1].copy(), history[k][2].copy()
        w = (t_ns - times[k]) / (times[k + 1] - times[k])
        return (1 - w) * history[k][1] + w * history[k + 1][1], (1 - w) * history[k][2] + w * history[k + 1][2]

    def pose_at(self, t_ns: int) -> np.ndarray:
        """(x, y, yaw) at t_ns, interpolated in the recorded motion (its ends outside it)."""
        return self._sample(t_ns)[0]

    def velocity_at(self, t_ns: int) -> np.ndarray:
        """World-frame (vx, vy, yaw rate) at t_ns."""
        return self._sample(t_ns)[1]
