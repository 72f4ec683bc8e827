"""The base follower's controller and the velocity-driven base, closed in simulation (no ROS graph)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from m2diffuser_ros.robot.timing import retime
from m2diffuser_ros.service.base_follower import (
    AT_END,
    CORRECTING,
    FOLLOWING,
    HOLDING,
    STOPPED,
    BaseFollower,
    BaseTrajectory,
    FollowerLimits,
    TrajectoryRefused,
)
from m2diffuser_ros.service.base_motion import VelocityBase
from m2diffuser_ros.units import NS_PER_S

START_NS = 1 * NS_PER_S
START_POSE = (1.0, 0.4, 0.3)


def planned_base(robot, dx=1.8, dy=0.9, dyaw=1.2, start_ns=START_NS) -> BaseTrajectory:
    """A plan-like base motion (smoothstep in x, y, yaw), re-timed as planner_node re-times its plans."""
    s = np.linspace(0, 1, 50)
    blend = 3 * s**2 - 2 * s**3
    path = np.zeros((50, 10))
    path[:, :3] = np.asarray(START_POSE) + np.outer(blend, [dx, dy, dyaw])
    timed = retime(path, None, robot.velocity_limits(torch.float64).numpy())
    return BaseTrajectory(start_ns, timed.times, timed.positions[:, :3].copy(), timed.velocities[:, :3].copy())


def closed_loop(follower, base, until_s, latency_s=0.0, noise_m=0.0, rate_hz=50.0, seed=0, on_step=None,
                yaw_noise_rad=None, from_s=0.0):
    """Run follower and base together from ``from_s`` to ``until_s``; returns the commands (state per step).

    The measured pose has Gaussian noise of ``noise_m`` on x, y and ``yaw_noise_rad`` (default noise_m / 2) on yaw."""
    rng = np.random.default_rng(seed)
    yaw_noise = noise_m / 2 if yaw_noise_rad is None else yaw_noise_rad
    t, dt, states = int(from_s * NS_PER_S), int(NS_PER_S / rate_hz), []
    while t < until_s * NS_PER_S:
        t += dt
        base.advance(t)
        measured_at = t - int(latency_s * NS_PER_S)
        pose = base.pose_at(measured_at) + np.r_[rng.normal(0, noise_m, 2), rng.normal(0, yaw_noise)]
        follower.update_pose(*pose, measured_at)
        command = follower.step(t)
        base.command(command.velocity, t)
        states.append(command)
        if on_step is not None:
            on_step(t, command)
    return states


def test_follows_a_plan_with_latency_noise_and_lag_to_its_end(robot):
    traj = planned_base(robot)
    follower, base = BaseFollower(FollowerLimits()), VelocityBase(START_POSE, lag_s=0.05)
    follower.follow(traj)
    worst = []

    def true_error(t, command):
        if command.state == FOLLOWING:
            ref, _ = traj.sample((t - START_NS) / NS_PER_S)
            worst.append(float(np.hypot(*(base.pose_at(t)[:2] - ref[:2]))))

    states = closed_loop(follower, base, 1 + traj.duration_s + 3, latency_s=0.03, noise_m=0.005, on_step=true_error)
    assert states[-1].state in AT_END and max(worst) <= 0.05, max(worst)
    end = base.pose_at(int((1 + traj.duration_s + 3) * NS_PER_S))
    assert np.hypot(*(end[:2] - traj.poses[-1, :2])) <= 0.03
    assert abs(math.degrees(math.remainder(end[2] - traj.poses[-1, 2], 2 * math.pi))) <= 2.0
    limits = FollowerLimits()
    v = np.array([s.velocity for s in states])
    assert np.abs(v[:, :2]).max() <= limits.max_linear_speed + 1e-9
    assert np.abs(np.diff(v[:, :2], axis=0)).max() <= limits.max_linear_accel * 0.02 + 1e-9


def test_a_stale_pose_stops_the_base_at_the_next_step(robot):
    follower = BaseFollower(FollowerLimits(max_pose_age_s=0.1))
    follower.follow(planned_base(robot, start_ns=0))
    follower.update_pose(*START_POSE, int(0.45 * NS_PER_S))
    assert follower.step(int(0.5 * NS_PER_S)).state == FOLLOWING
    command = follower.step(int(0.56 * NS_PER_S))  # the pose is now 110 ms old
    assert command.state == STOPPED and "ms old" in command.reason and not command.velocity.any()
    follower.update_pose(*START_POSE, int(0.57 * NS_PER_S))
    assert follower.step(int(0.58 * NS_PER_S)).state == STOPPED, "stays stopped until a new trajectory"


def test_a_replacing_trajectory_is_followed_from_its_own_start(robot):
    first, second = planned_base(robot), planned_base(robot, dx=-0.5, dy=0.0, dyaw=0.0, start_ns=3 * NS_PER_S)
    follower, base = BaseFollower(), VelocityBase(START_POSE)
    follower.follow(first)
    closed_loop(follower, base, 2.0)
    assert "replaces" in follower.follow(second)
    mid = base.pose_at(2 * NS_PER_S)
    states = closed_loop(follower, base, 3 + second.duration_s + 2)
    assert states[-1].state in AT_END
    # the second trajectory starts where it says (not where the base was), and ends at its own end
    assert np.allclose(second.sample(0)[0], second.poses[0]) and not np.allclose(mid[:2], second.poses[0, :2], atol=0.05)
    assert np.hypot(*(base.pose_at(int((3 + second.duration_s + 2) * NS_PER_S))[:2] - second.poses[-1, :2])) <= 0.03


def _message(times, positions, stamp_ns=0, names=("base_x", "base_y", "base_theta")):
    points = [SimpleNamespace(positions=list(p), velocities=[], accelerations=[],
                              time_from_start=SimpleNamespace(sec=int(t), nanosec=int(round((t % 1) * 1e9))))
              for t, p in zip(times, positions)]
    stamp = SimpleNamespace(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)
    return SimpleNamespace(joint_names=list(names), points=points, header=SimpleNamespace(stamp=stamp))


def test_bad_trajectories_and_poses_are_refused_with_the_reason():
    ok = _message([0.0, 1.0], [START_POSE, (1.5, 0.4, 0.3)], stamp_ns=7)
    traj = BaseTrajectory.from_message(ok, received_ns=99)
    assert traj.start_ns == 7 and np.allclose(traj.velocities[0], [0.5, 0, 0]), "velocities from the path's slope"
    assert BaseTrajectory.from_message(_message([0.0, 1.0], [START_POSE] * 2), 99).start_ns == 99  # zero stamp: now
    with pytest.raises(TrajectoryRefused, match="not strictly increasing"):
        BaseTrajectory.from_message(_message([0.0, 1.0, 1.0], [START_POSE] * 3), 0)
    with pytest.raises(TrajectoryRefused, match="lacks the base joints"):
        BaseTrajectory.from_message(_message([0.0, 1.0], [(0.0,), (1.0,)], names=("joint_1",)), 0)
    with pytest.raises(ValueError, match="not finite"):
        BaseFollower().update_pose(float("nan"), 0.0, 0.0, 0)


def test_velocity_base_drops_a_stale_command_and_delays_by_its_latency():
    base = VelocityBase((0.0, 0.0, 0.0), command_latency_s=0.05, command_timeout_s=0.25)
    base.command((1.0, 0.0, 0.0), 0)
    assert base.advance(int(0.05 * NS_PER_S))[0] == pytest.approx(0.0, abs=1e-3)  # not in force before 50 ms
    x = base.advance(int(0.25 * NS_PER_S))[0]
    assert x == pytest.approx(0.2, abs=5e-3)
    assert base.advance(NS_PER_S)[0] == pytest.approx(0.25, abs=5e-3), "the command times out 0.25 s after it is due"


NOISE_M, NOISE_RAD = 0.005, math.radians(0.3)  # the motion capture's noise, as measured on the robot


def hold_after_a_plan(robot, limits, hold_s=12.0, seed=0):
    """Follow a plan with 30 ms latency, 50 ms lag and 5 mm / 0.3 deg noise, then hold ``hold_s`` s; returns
    (trajectory, base, the commands after the end (N, 3) body frame, their states, the end time in s)."""
    traj = planned_base(robot)
    follower, base = BaseFollower(limits), VelocityBase(START_POSE, lag_s=0.05)
    follower.follow(traj)
    end_s = 1 + traj.duration_s
    states = closed_loop(follower, base, end_s + hold_s, latency_s=0.03, noise_m=NOISE_M, yaw_noise_rad=NOISE_RAD,
                         seed=seed)
    after = [c for c in states if c.state in AT_END]
    return traj, base, follower, np.array([c.velocity for c in after]), [c.state for c in after], end_s


def final_error(traj, base, t_s):
    pose = base.pose_at(int(t_s * NS_PER_S))
    return (float(np.hypot(*(pose[:2] - traj.poses[-1, :2]))),
            abs(math.degrees(math.remainder(pose[2] - traj.poses[-1, 2], 2 * math.pi))))


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_at_the_end_the_base_holds_still_in_motion_capture_noise(robot, seed):
    traj, base, follower, v, states, end_s = hold_after_a_plan(robot, FollowerLimits(), seed=seed)
    speed = np.hypot(v[:, 0], v[:, 1])
    assert speed.max() <= 0.005 + 1e-12, f"commanded {speed.max() * 100:.2f} cm/s while holding"
    assert np.abs(v[:, 2]).max() <= FollowerLimits().hold_max_angular_speed + 1e-12
    position_m, yaw_deg = final_error(traj, base, end_s + 12.0)
    assert position_m <= 0.01 and yaw_deg <= 1.0, (position_m, yaw_deg)
    # once settled it holds: zero commands, no correction on noise alone
    settled = states[len(states) // 2:]
    assert set(settled) == {HOLDING} and not v[len(states) // 2:].any(), (set(settled), follower.corrections)
    assert "zero command" in follower.reason and "filtered" in follower.reason


def test_a_plain_deadband_chases_the_noise(robot):
    """The same run with the raw error and a 3 mm deadband (no filter, no hysteresis, full speed): the noise
    itself makes it command several cm/s, which is what the filtered hold removes."""
    chasing = FollowerLimits(hold_tolerance_m=0.003, hold_tolerance_rad=0.003, hold_drift_m=0.003, hold_drift_rad=0.003,
                             hold_filter_s=0.0, hold_max_linear_speed=1.3, hold_max_angular_speed=4.0)
    _, _, _, v, states, _ = hold_after_a_plan(robot, chasing, hold_s=6.0)
    assert np.hypot(v[:, 0], v[:, 1]).max() > 0.01 and CORRECTING in states[len(states) // 2:]


def test_a_real_drift_is_corrected_slowly_and_then_held_again(robot):
    limits = FollowerLimits()
    traj, base, follower, _, _, end_s = hold_after_a_plan(robot, limits, hold_s=6.0)
    assert follower.state == HOLDING
    base.displace((0.03, -0.02, math.radians(2.0)))  # pushed: 3.6 cm and 2 deg off
    states = closed_loop(follower, base, end_s + 30.0, latency_s=0.03, noise_m=NOISE_M, yaw_noise_rad=NOISE_RAD,
                         seed=7, from_s=end_s + 6.0)
    kinds = [c.state for c in states]
    assert CORRECTING in kinds and kinds[-1] == HOLDING and follower.corrections == 1, (follower.corrections, kinds[-1])
    v = np.array([c.velocity for c in states])
    assert np.hypot(v[:, 0], v[:, 1]).max() <= limits.hold_max_linear_speed + 1e-12
    position_m, yaw_deg = final_error(traj, base, end_s + 30.0)
    assert position_m <= limits.hold_drift_m and yaw_deg <= math.degrees(limits.hold_drift_rad), (position_m, yaw_deg)


def test_hold_settings_are_checked():
    from m2diffuser_ros.service.config import BaseFollowerConfig

    with pytest.raises(ValueError, match="hysteresis"):
        BaseFollowerConfig(hold_tolerance_m=0.01, hold_drift_m=0.005)
    limits = BaseFollowerConfig(hold_filter_s=0.25).limits()
    assert limits.hold_filter_s == 0.25 and limits.hold_max_linear_speed == 0.005
