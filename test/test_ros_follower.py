"""On a real robot, over real DDS: an unlabelled scan plus a detector's box, the plan, and the base
following it through velocity commands closed by the (simulated) motion capture.

The planner is the small UNTRAINED checkpoint with its validity thresholds opened (the node's
mechanics, not planning quality); the follower tests drive vicon_standin's velocity-mode base with
plan-like base trajectories re-timed as planner_node re-times its plans.
"""

from __future__ import annotations

import math
import time

import numpy as np
import pytest
import torch
from builtin_interfaces.msg import Duration
from nav_msgs.msg import Odometry
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint
from visualization_msgs.msg import Marker

from m2diffuser_ros.planner.validity import open_validity_parameters
from m2diffuser_ros.robot import BASE_JOINTS
from m2diffuser_ros.robot.timing import retime
from m2diffuser_ros.ros.base_follower import BaseFollowerNode
from m2diffuser_ros.ros.graph import Inbox, wait_for
from m2diffuser_ros.ros.planner_node import PlannerNode
from m2diffuser_ros.ros.scan_publisher import ScanPublisher, load_scene_cloud
from m2diffuser_ros.ros.vicon_standin import ViconStandin
from m2diffuser_ros.scene.labels import LABEL_OBJECT
from m2diffuser_ros.scene.pointcloud import decode_pointcloud2
from m2diffuser_ros.service.config import ScanPublisherConfig
from m2diffuser_ros.tools.fixtures import tiny_checkpoint
from m2diffuser_ros.units import NS_PER_S, stamp_to_ns

pytestmark = pytest.mark.ros

FAST = {"planner.num_candidates": 2, "planner.guidance.refine_steps": 0, "planner.guidance.inner_steps": 1,
        "planner.guidance.scale": 1.0, "planner.guidance.grad_clip": 0.1, "planner.validity.surface_points": 256,
        "planner.polish.end_iterations": 10, "planner.polish.trajectory_iterations": 0, "pose.max_age_s": 5.0,
        **open_validity_parameters()}


def object_box(margin=0.02, frame="world") -> Marker:
    """What a detector would report for the bundled scan's target: the labelled object's box, grown."""
    cloud = decode_pointcloud2(load_scene_cloud(ScanPublisherConfig()))
    pts = cloud.points[cloud.labels == LABEL_OBJECT]
    lo, hi = pts.min(0) - margin, pts.max(0) + margin
    box = Marker(type=Marker.CUBE, action=Marker.ADD)
    box.header.frame_id = frame
    box.pose.position.x, box.pose.position.y, box.pose.position.z = (float(v) for v in (lo + hi) / 2)
    box.pose.orientation.w = 1.0
    box.scale.x, box.scale.y, box.scale.z = (float(v) for v in hi - lo)
    return box


def test_an_unlabelled_scan_and_a_target_box_give_a_published_grasp_plan(graph, tmp_path):
    scans = graph.add(ScanPublisher("scan_bare", **graph.node_kwargs({"rate_hz": 5.0, "labels": False,
                                                                      "topic": "/bare/points"})))
    vicon = graph.add(ViconStandin("vicon_bare", **graph.node_kwargs({"odom_topic": "/bare/odom"})))
    params = {"checkpoint": str(tiny_checkpoint(tmp_path / "tiny")), "scan.topic": "/bare/points",
              "pose.topic": "/bare/odom", "output.base_topic": "/bare/base", "output.arm_topic": "/bare/arm", **FAST}
    node = graph.add(PlannerNode("planner_bare", **graph.node_kwargs(params)))
    base_inbox = Inbox(graph, JointTrajectory, "/bare/base")
    arm_inbox = Inbox(graph, JointTrajectory, "/bare/arm")
    boxes = graph.client.create_publisher(Marker, "/planner_bare/target_box", 10)
    wait_for(lambda: node.scan.count > 0 and node.pose.count > 0, 20.0, "a scan and a pose")
    assert "label" not in {f.name for f in node.scan.snapshot()[0].fields}

    refused = graph.call("/planner_bare/plan_grasp", Trigger, timeout=60.0)
    assert not refused.success and "object points" in refused.message, refused.message  # no labels, no box

    def call_with(box):
        boxes.publish(box)
        wait_for(lambda: node.boxes["grasp"].msg is not None and node.boxes["grasp"].msg.scale.x == box.scale.x,
                 10.0, "the box at the planner")
        return graph.call("/planner_bare/plan_grasp", Trigger, timeout=120.0)

    empty = object_box()
    empty.pose.position.z += 5.0  # in the air: no scan point
    response = call_with(empty)
    assert not response.success and "holds no scan point" in response.message, response.message
    unknown = object_box(frame="camera_link")
    response = call_with(unknown)
    assert not response.success and "cannot resolve" in response.message and "camera_link" in response.message
    # a loose box (5 cm around the object): the object is segmented from the table it stands on
    response = call_with(object_box(margin=0.05))
    assert response.success and "target from ~/target_box: " in response.message, response.message
    assert "are the object (support at z = 0.750 m)" in response.message, response.message
    base, arm = base_inbox.wait(1, 10.0, "the base part"), arm_inbox.wait(1, 10.0, "the arm part")
    start = stamp_to_ns(base.header.stamp)
    assert start > 0 and stamp_to_ns(arm.header.stamp) == start, "arm and base start together, at a stamp ahead"
    assert scans.published > 0 and vicon.published > 0
    for n in (node, vicon, scans):
        graph.remove(n)


def base_trajectory(robot, start_pose, delta, start_ns) -> JointTrajectory:
    s = np.linspace(0, 1, 50)
    blend = 3 * s**2 - 2 * s**3
    path = np.zeros((50, 10))
    path[:, :3] = np.asarray(start_pose) + np.outer(blend, delta)
    timed = retime(path, None, robot.velocity_limits(torch.float64).numpy())
    msg = JointTrajectory(joint_names=list(BASE_JOINTS))
    msg.header.frame_id = "world"
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(int(start_ns), NS_PER_S)
    for t, p, v in zip(timed.times, timed.positions[:, :3], timed.velocities[:, :3]):
        sec, nsec = divmod(int(round(t * NS_PER_S)), NS_PER_S)
        msg.points.append(JointTrajectoryPoint(positions=[float(x) for x in p], velocities=[float(x) for x in v],
                                               time_from_start=Duration(sec=sec, nanosec=nsec)))
    msg.points[-1].velocities = [0.0, 0.0, 0.0]
    return msg


@pytest.fixture(scope="module")
def loop(graph):
    """vicon_standin (velocity mode: 30 ms motion-capture latency, 5 mm / 0.3 deg noise, 50 ms lag) + base_follower."""
    vicon = graph.add(ViconStandin("vicon_loop", **graph.node_kwargs({
        "mode": "velocity", "odom_topic": "/loop/odom", "cmd_topic": "/loop/cmd_vel", "latency_s": 0.03,
        "position_noise_m": 0.005, "yaw_noise_rad": math.radians(0.3), "velocity_lag_s": 0.05, "reliability": "reliable"})))
    # pose.max_age_s 2.0 instead of 0.1: a loaded 2-core CI machine has stalled this process's motion-capture
    # stand-in for up to 0.9 s, and a stale pose stops the follower for good (as it should on the robot); the
    # reaction to a stale pose is measured against the setting, whatever it is
    follower = graph.add(BaseFollowerNode("follower_loop", **graph.node_kwargs({
        "trajectory_topic": "/loop/base", "pose.topic": "/loop/odom", "cmd_topic": "/loop/cmd_vel",
        "pose.max_age_s": 2.0})))
    publisher = graph.client.create_publisher(JointTrajectory, "/loop/base", 10)
    wait_for(lambda: follower.follower.pose is not None, 10.0, "a pose at the follower")
    wait_for(lambda: publisher.get_subscription_count() > 0, 10.0, "the follower's subscription")
    return {"vicon": vicon, "follower": follower, "publisher": publisher}


def now_ns(node) -> int:
    return node.get_clock().now().nanoseconds


def true_pose(vicon) -> np.ndarray:
    return vicon.base.pose_at(now_ns(vicon))


def test_the_follower_drives_the_base_to_the_plan_end_within_3_cm_and_2_deg(graph, loop, robot):
    vicon, follower = loop["vicon"], loop["follower"]
    start = true_pose(vicon)
    msg = base_trajectory(robot, start, (0.9, -0.5, 0.8), now_ns(follower) + int(0.3 * NS_PER_S))
    loop["publisher"].publish(msg)
    end = np.array(msg.points[-1].positions)
    duration = msg.points[-1].time_from_start.sec + msg.points[-1].time_from_start.nanosec / NS_PER_S
    wait_for(lambda: follower.follower.state == "holding", duration + 10.0, "the end of the trajectory")
    time.sleep(1.0)
    final = true_pose(vicon)
    assert np.hypot(*(final[:2] - end[:2])) <= 0.03, (final, end)
    assert abs(math.degrees(math.remainder(final[2] - end[2], 2 * math.pi))) <= 2.0
    assert follower.follower.max_position_error_m <= 0.05, follower.follower.max_position_error_m
    status = Inbox(graph, "diagnostic_msgs/DiagnosticStatus", "/follower_loop/status").wait(1, 5.0, "a status")
    assert {kv.key for kv in status.values} >= {"state", "progress", "max_position_error_m"}
    periods = np.array(list(follower.periods_s)[-200:])
    assert abs(np.median(periods) - 0.02) < 0.005


def test_after_the_end_the_base_holds_still_within_1_cm_and_1_deg(graph, loop, robot):
    vicon, follower = loop["vicon"], loop["follower"]
    statuses = Inbox(graph, "diagnostic_msgs/DiagnosticStatus", "/follower_loop/status")
    msg = base_trajectory(robot, true_pose(vicon), (0.6, 0.3, 0.5), now_ns(follower) + int(0.3 * NS_PER_S))
    loop["publisher"].publish(msg)
    end = np.array(msg.points[-1].positions)
    end_ns = stamp_to_ns(msg.header.stamp) + msg.points[-1].time_from_start.sec * NS_PER_S \
        + msg.points[-1].time_from_start.nanosec
    wait_for(lambda: now_ns(follower) > end_ns + 5 * NS_PER_S, (end_ns - now_ns(follower)) / NS_PER_S + 30.0,
             "5 s after the trajectory's end")
    after = np.array([c for c in list(follower.commands) if c[0] >= end_ns])
    speed = np.hypot(after[:, 1], after[:, 2])
    assert len(after) > 100 and speed.max() <= 0.005 + 1e-9, f"commanded {speed.max() * 100:.2f} cm/s after the end"
    final = true_pose(vicon)
    print(f"after the end: {len(after)} commands, max {speed.max() * 100:.2f} cm/s; final error "
          f"{np.hypot(*(final[:2] - end[:2])) * 100:.2f} cm / "
          f"{abs(math.degrees(math.remainder(final[2] - end[2], 2 * math.pi))):.2f} deg")
    assert np.hypot(*(final[:2] - end[:2])) <= 0.01, (final, end)
    assert abs(math.degrees(math.remainder(final[2] - end[2], 2 * math.pi))) <= 1.0, (final, end)
    count = len(statuses)
    status = statuses.wait(count + 1, 5.0, "a status after the end")
    values = {kv.key: kv.value for kv in status.values}
    assert values["state"] in ("holding", "correcting") and "hold_corrections" in values, values
    assert follower.follower.state in ("holding", "correcting") and follower.follower.corrections <= 1


def test_a_replaced_trajectory_is_followed_from_the_new_start(graph, loop, robot):
    vicon, follower = loop["vicon"], loop["follower"]
    start = true_pose(vicon)
    loop["publisher"].publish(base_trajectory(robot, start, (1.5, 0.0, 0.0), now_ns(follower)))
    wait_for(lambda: follower.follower.state == "following", 5.0, "following the first trajectory")
    time.sleep(1.5)
    second = base_trajectory(robot, true_pose(vicon), (0.0, 0.6, -0.4), now_ns(follower) + int(0.2 * NS_PER_S))
    loop["publisher"].publish(second)
    wait_for(lambda: follower.follower.trajectory is not None
             and np.allclose(follower.follower.trajectory.poses[-1], second.points[-1].positions), 5.0, "the new trajectory")
    assert follower.follower.trajectory.start_ns == stamp_to_ns(second.header.stamp)
    duration = second.points[-1].time_from_start.sec + second.points[-1].time_from_start.nanosec / NS_PER_S
    wait_for(lambda: follower.follower.state == "holding", duration + 10.0, "the end of the new trajectory")
    time.sleep(0.5)
    assert np.hypot(*(true_pose(vicon)[:2] - np.array(second.points[-1].positions[:2]))) <= 0.03


def test_bad_input_to_the_follower_is_refused_and_it_keeps_serving(graph, loop, robot):
    follower = loop["follower"]
    bad = base_trajectory(robot, true_pose(loop["vicon"]), (0.5, 0.0, 0.0), 0)
    bad.points[5].time_from_start = bad.points[4].time_from_start
    before = len(follower.refusals)
    loop["publisher"].publish(bad)
    wait_for(lambda: len(follower.refusals) > before, 5.0, "the refusal")
    assert "not strictly increasing" in follower.refusals[-1]
    nan_pose = graph.client.create_publisher(Odometry, "/loop/odom", 10)
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = "world", "base_link"
    odom.header.stamp = follower.get_clock().now().to_msg()
    odom.pose.pose.position.x = float("nan")
    odom.pose.pose.orientation.w = 1.0
    nan_pose.publish(odom)
    wait_for(lambda: any("pose refused" in r for r in follower.refusals), 5.0, "the NaN pose refusal")
    count = len(follower.commands)
    wait_for(lambda: len(follower.commands) > count + 10, 5.0, "commands after the bad input")
    assert graph.call("/follower_loop/stop", Trigger, timeout=10.0).success
    assert follower.follower.state == "stopped"


def test_a_pose_stream_that_stops_gives_zero_velocity_within_100_ms(graph, loop, robot):
    vicon, follower = loop["vicon"], loop["follower"]
    loop["publisher"].publish(base_trajectory(robot, true_pose(vicon), (2.0, 0.0, 0.0), now_ns(follower)))
    wait_for(lambda: follower.follower.state == "following", 5.0, "following")
    time.sleep(1.0)
    graph.remove(vicon)  # the motion capture goes silent
    stale_at = follower.follower.pose_ns + int(follower.config.pose.max_age_s * NS_PER_S)
    wait_for(lambda: follower.follower.state == "stopped", 5.0, "the stop")
    zero = next(t for t, vx, vy, wz in follower.commands if t > stale_at and vx == vy == wz == 0.0)
    assert (zero - stale_at) / NS_PER_S <= 0.1, (zero - stale_at) / NS_PER_S
    assert "ms old" in follower.follower.reason
