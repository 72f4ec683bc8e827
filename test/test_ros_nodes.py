"""The three nodes over real DDS in one process (own rclpy context, own domain id per process).

The planner uses a small UNTRAINED checkpoint written to tmp_path: these tests check the node's
mechanics (inputs, services, messages, failure reasons, concurrency), not planning quality. The
"good" node opens its validity thresholds so every plan publishes; the "strict" node keeps the
shipped thresholds, listens on private topics fed by the test, and produces every refusal.
"""

import math
import threading
import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2, PointField
from std_srvs.srv import Trigger
from trajectory_msgs.msg import JointTrajectory
from visualization_msgs.msg import MarkerArray

from m2diffuser_ros.planner.validity import open_validity_parameters
from m2diffuser_ros.robot import ARM_JOINTS, BASE_JOINTS, JOINT_NAMES, home_configuration
from m2diffuser_ros.ros.graph import Graph, Inbox, wait_for
from m2diffuser_ros.ros.planner_node import PlannerNode
from m2diffuser_ros.ros.qos import latched_qos
from m2diffuser_ros.ros.scan_publisher import ScanPublisher
from m2diffuser_ros.ros.vicon_standin import ViconStandin
from m2diffuser_ros.scene.pointcloud import encode_pointcloud2, fill_message
from m2diffuser_ros.scene.synthetic import DEMO_POSE, make_demo_scene
from m2diffuser_ros.service.markers import NS_PATH, NS_SPHERES
from m2diffuser_ros.service.startup import StartupError
from m2diffuser_ros.service.targets import HeldObject
from m2diffuser_ros.service.trajectory import check_joint_trajectory, trajectory_arrays
from m2diffuser_ros.tools.fixtures import tiny_checkpoint

pytestmark = pytest.mark.ros

# Few, strong guided steps: the untrained test network's base then ends near its target, so the
# scene stays inside the crop box for the next request of the pick-and-place sequence.
FAST = {"planner.num_candidates": 2, "planner.guidance.refine_steps": 0, "planner.guidance.inner_steps": 1,
        "planner.guidance.scale": 1.0, "planner.guidance.grad_clip": 0.1, "planner.validity.surface_points": 256,
        "planner.polish.end_iterations": 10, "planner.polish.trajectory_iterations": 0}
OPEN = open_validity_parameters()
NS = 1_000_000_000


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    return tiny_checkpoint(tmp_path_factory.mktemp("ros_nodes") / "tiny")


@pytest.fixture(scope="module")
def sim(graph, checkpoint):
    """scan_publisher + vicon_standin (fast playback) + a planner node that publishes every plan."""
    scans = graph.add(ScanPublisher(**graph.node_kwargs({"rate_hz": 5.0})))
    vicon = graph.add(ViconStandin(**graph.node_kwargs({"playback_rate": 60.0})))
    # pose.max_age_s: a 2-core CPU under a full test run can stall the process for a second or two; the
    # age refusal itself is tested on the strict node
    node = graph.add(PlannerNode(**graph.node_kwargs({"checkpoint": str(checkpoint), **FAST, **OPEN, "pose.max_age_s": 5.0})))
    inboxes = {name: Inbox(graph, JointTrajectory, topic, qos) for name, topic, qos in (
        ("whole", "/planner_node/trajectory", latched_qos()), ("arm", "/arm_controller/joint_trajectory", 10),
        ("base", "/base_controller/joint_trajectory", 10))}
    inboxes["markers"] = Inbox(graph, MarkerArray, "/planner_node/markers", latched_qos())
    wait_for(lambda: node.scan.count > 0 and node.pose.count > 0, 20.0, "a scan and a pose at the planner")
    return {"scans": scans, "vicon": vicon, "node": node, **inboxes}


def settle(sim):
    """Wait until the simulated base stopped and the planner has a pose from after that."""
    vicon, node = sim["vicon"], sim["node"]
    wait_for(lambda: not vicon.base.moving(vicon.get_clock().now().nanoseconds), 30.0, "the base to stop")
    count = node.pose.count
    wait_for(lambda: node.pose.count > count + 2, 5.0, "fresh poses")


def plan_and_collect(graph, sim, kind):
    counts = {k: len(sim[k]) for k in ("whole", "arm", "base", "markers")}
    response = graph.call(f"/planner_node/plan_{kind}", Trigger, timeout=120.0)
    assert response.success, response.message
    assert "trajectory published" in response.message
    for k in counts:
        sim[k].wait(counts[k] + 1, 10.0, f"{k} message after plan_{kind}")
    return response, sim["whole"].last, sim["arm"].last, sim["base"].last


def check_published(whole, arm, base, start):
    """Controller rules, split consistency, and the start at the current configuration."""
    for msg, joints in ((whole, JOINT_NAMES), (arm, ARM_JOINTS), (base, BASE_JOINTS)):
        assert check_joint_trajectory(msg, joints) == []
    names, times, pos, vel = trajectory_arrays(whole)
    for part in (arm, base):
        pnames, ptimes, ppos, pvel = trajectory_arrays(part)
        cols = [names.index(n) for n in pnames]
        np.testing.assert_array_equal(ptimes, times)
        np.testing.assert_array_equal(ppos, pos[:, cols])
        np.testing.assert_array_equal(pvel, vel[:, cols])
    # yaw comes back from the motion-capture quaternion wrapped to (-pi, pi]: compare angles modulo 2 pi
    diff = pos[0] - start
    diff[2] = math.remainder(diff[2], 2 * math.pi)
    np.testing.assert_allclose(diff, 0.0, atol=1e-6)
    assert -math.pi <= pos[0, 2] <= math.pi
    return pos


def test_grasp_place_goal_against_scan_publisher_and_vicon(graph, sim):
    node, vicon = sim["node"], sim["vicon"]
    settle(sim)
    start = np.concatenate([vicon.base.pose_at(vicon.get_clock().now().nanoseconds), home_configuration().numpy()[3:]])
    _, whole, arm, base = plan_and_collect(graph, sim, "grasp")
    grasp = check_published(whole, arm, base, start)
    assert node.held is not None and node.held.object_id == "object"
    markers = sim["markers"].last
    assert {m.ns for m in markers.markers} >= {NS_PATH, NS_SPHERES}

    # the base followed the grasp's base part; the next plan starts where the grasp ended
    settle(sim)
    np.testing.assert_allclose(vicon.base.pose_at(vicon.get_clock().now().nanoseconds), grasp[-1, :3], atol=1e-9)
    assert node.pose.snapshot()[0].header.frame_id == "world"
    _, whole, arm, base = plan_and_collect(graph, sim, "place")
    place = check_published(whole, arm, base, grasp[-1])

    settle(sim)
    goal = PoseStamped()
    goal.header.frame_id = "world"
    goal.pose.position.x, goal.pose.position.y, goal.pose.position.z = 2.0, 1.0, 0.9
    goal.pose.orientation.w = 1.0
    publisher = graph.client.create_publisher(PoseStamped, "/planner_node/goal_pose", 10)
    wait_for(lambda: publisher.get_subscription_count() > 0, 10.0, "the goal subscription")
    count = node.goal.count
    publisher.publish(goal)
    wait_for(lambda: node.goal.count > count, 10.0, "the goal at the planner")
    _, whole, arm, base = plan_and_collect(graph, sim, "goal")
    check_published(whole, arm, base, place[-1])

    assert graph.call("/planner_node/release", Trigger).success
    response = graph.call("/planner_node/plan_place", Trigger)
    assert not response.success and "nothing is held" in response.message


def test_a_late_subscriber_gets_the_last_trajectory(graph, sim):
    if not len(sim["whole"]):
        plan_and_collect(graph, sim, "grasp")
    late = Inbox(graph, JointTrajectory, "/planner_node/trajectory", latched_qos())
    late.wait(1, 10.0, "the latched trajectory")
    assert trajectory_arrays(late.last)[1][-1] == trajectory_arrays(sim["whole"].last)[1][-1]


class SlowPlanner:
    """The real planner, made to plan several times per request (real CPU load, several seconds)."""

    def __init__(self, planner, repeats):
        self.inner, self.repeats, self.started = planner, repeats, threading.Event()
        self.robot, self.config, self.model = planner.robot, planner.config, planner.model

    def plan(self, *args, **kwargs):
        self.started.set()
        for _ in range(self.repeats - 1):
            self.inner.plan(*args, **kwargs)
        return self.inner.plan(*args, **kwargs)


@pytest.mark.slow
def test_inputs_keep_arriving_during_a_plan_and_a_second_request_is_busy(graph, sim):
    node = sim["node"]
    settle(sim)
    slow = SlowPlanner(node.planner, repeats=6)
    node.planner = slow
    try:
        future, done = graph.call_async("/planner_node/plan_grasp", Trigger)
        assert slow.started.wait(30.0), "the plan did not start"
        scans, poses = node.scan.count, node.pose.count
        busy = graph.call("/planner_node/plan_goal", Trigger, timeout=10.0)
        assert not busy.success and busy.message.startswith("busy: a plan_grasp request has been planning for")
        assert done.wait(180.0), "the slow plan did not finish"
        assert future.result().success, future.result().message
        assert node.scan.count >= scans + 3, (scans, node.scan.count)  # 5 Hz over a multi-second plan
        assert node.pose.count >= poses + 20, (poses, node.pose.count)  # 50 Hz
    finally:
        node.planner = slow.inner
    assert graph.call("/planner_node/release", Trigger).success  # and it answers the next request


# ------------------------------------------------------------------ refusals
@pytest.fixture(scope="module")
def strict(graph, checkpoint):
    """A planner with the shipped validity thresholds on private topics that only the test feeds."""
    node = graph.add(PlannerNode("strict_planner", **graph.node_kwargs({
        "checkpoint": str(checkpoint), "warmup": False, "scan.topic": "/strict/points", "pose.topic": "/strict/odom",
        "goal_topic": "/strict/goal", "output.trajectory_topic": "/strict/trajectory",
        "output.arm_topic": "/strict/arm", "output.base_topic": "/strict/base",
        "output.markers_topic": "/strict/markers", "pose.max_age_s": 2.0, **FAST,
        "planner.polish.enabled": False})))  # the sampler alone: an untrained network then never meets the thresholds
    client = graph.client
    pubs = {"scan": client.create_publisher(PointCloud2, "/strict/points", 10),
            "pose": client.create_publisher(Odometry, "/strict/odom", 10),
            "goal": client.create_publisher(PoseStamped, "/strict/goal", 10)}
    wait_for(lambda: all(p.get_subscription_count() > 0 for p in pubs.values()), 10.0, "strict subscriptions")
    points, labels = make_demo_scene(n_points=30000, seed=1)
    return {"node": node, "pubs": pubs, "points": points, "labels": labels}


def now_ns(graph):
    return graph.client.get_clock().now().nanoseconds


def send_scan(graph, strict, labels=None, frame="world", age_s=0.0, points=None):
    node = strict["node"]
    cloud = encode_pointcloud2(strict["points"] if points is None else points,
                               strict["labels"] if labels is None else labels, frame, now_ns(graph) - int(age_s * NS))
    count = node.scan.count
    strict["pubs"]["scan"].publish(fill_message(cloud, PointCloud2(), PointField))
    wait_for(lambda: node.scan.count > count, 10.0, "the scan at the strict planner")


def send_pose(graph, strict, frame="world", child="base_link", age_s=0.0, roll=0.0):
    node = strict["node"]
    msg = Odometry()
    t = now_ns(graph) - int(age_s * NS)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t, NS)
    msg.header.frame_id, msg.child_frame_id = frame, child
    msg.pose.pose.position.x, msg.pose.pose.position.y = DEMO_POSE.x, DEMO_POSE.y
    cr, sr, cy, sy = math.cos(roll / 2), math.sin(roll / 2), math.cos(DEMO_POSE.yaw / 2), math.sin(DEMO_POSE.yaw / 2)
    o = msg.pose.pose.orientation
    o.w, o.x, o.y, o.z = cr * cy, sr * cy, -sr * sy, cr * sy
    count = node.pose.count
    strict["pubs"]["pose"].publish(msg)
    wait_for(lambda: node.pose.count > count, 10.0, "the pose at the strict planner")


def ask(graph, kind):
    response = graph.call(f"/strict_planner/{kind}", Trigger, timeout=120.0)
    assert not response.success, response.message
    return response.message


def test_every_refusal_names_its_reason_and_the_node_keeps_answering(graph, strict):
    node = strict["node"]
    assert "no scan received yet on /strict/points (sensor_msgs/PointCloud2)" in ask(graph, "plan_grasp")
    send_scan(graph, strict)
    assert "no base pose received yet on /strict/odom (nav_msgs/Odometry)" in ask(graph, "plan_grasp")
    assert "nothing is held" in ask(graph, "plan_place")
    assert "nothing is held" in ask(graph, "release")

    send_scan(graph, strict, age_s=30.0)
    send_pose(graph, strict)
    assert "scan is too old: stamped 30." in ask(graph, "plan_grasp")
    send_scan(graph, strict)
    send_pose(graph, strict, age_s=6.0)
    assert "base pose is too old: stamped 6." in ask(graph, "plan_grasp")

    send_scan(graph, strict, frame="map")
    send_pose(graph, strict)
    message = ask(graph, "plan_grasp")
    assert message.startswith("frames disagree") and "'map'" in message and "'world'" in message
    send_scan(graph, strict)
    send_pose(graph, strict, frame="odom")
    assert "frames disagree: the base pose is given in 'odom', but world_frame is 'world'" in ask(graph, "plan_grasp")
    send_pose(graph, strict, roll=math.radians(30))
    assert "bad base pose" in ask(graph, "plan_grasp") and "tilt" in ask(graph, "plan_grasp")

    send_scan(graph, strict, labels=np.where(strict["labels"] == 1, 0, strict["labels"]).astype(np.uint32))
    send_pose(graph, strict)
    assert "no object points (label 1) left inside the crop box" in ask(graph, "plan_grasp")
    bad = strict["labels"].copy()
    bad[:10] = 9
    send_scan(graph, strict, labels=bad)
    send_pose(graph, strict)
    message = ask(graph, "plan_grasp")
    assert message.startswith("malformed scan") and "'label'" in message and "9 (10 points)" in message

    send_scan(graph, strict, labels=np.where(strict["labels"] == 2, 0, strict["labels"]).astype(np.uint32))
    send_pose(graph, strict)
    node.held = HeldObject("cup", np.zeros((10, 3), np.float32), np.array([0.05, 0.05, 0.1]), np.eye(4))
    try:
        assert "no placement points (label 2) left inside the crop box" in ask(graph, "plan_place")
    finally:
        node.held = None

    send_scan(graph, strict)
    send_pose(graph, strict)
    assert "no goal pose received yet on /strict/goal" in ask(graph, "plan_goal")
    goal = PoseStamped()
    goal.header.frame_id = "map"
    goal.pose.orientation.w = 1.0
    count = node.goal.count
    strict["pubs"]["goal"].publish(goal)
    wait_for(lambda: node.goal.count > count, 10.0, "the goal")
    send_pose(graph, strict)  # fresh again: under load the pose above can outlive the 0.5 s age limit
    assert "frames disagree: goal pose frame 'map'" in ask(graph, "plan_goal")

    # an untrained network never meets the shipped thresholds: the reason names the constraint
    send_pose(graph, strict)
    message = ask(graph, "plan_grasp")
    assert message.startswith("no valid trajectory: failed: "), message
    constraints = ("scene collision", "self-collision", "beyond its limit", "step exceeds", "grasp position error",
                   "grasp orientation error")
    assert any(c in message for c in constraints) and "0/4 candidates valid" in message, message  # 2 sampled, 2 repaired
    assert "plan B: repair: 0 of 2 valid" in message, message
    assert node.outcomes[-1].kind == "grasp" and not node.outcomes[-1].success
    assert all(not o.success for o in node.outcomes)


def test_startup_refuses_a_missing_or_mismatched_checkpoint(graph, checkpoint, tmp_path):
    with pytest.raises(StartupError, match="not found"):
        PlannerNode("no_model", **graph.node_kwargs({"checkpoint": str(tmp_path / "absent")}))
    bad = tmp_path / "bad"
    bad.mkdir()
    for f in checkpoint.iterdir():
        (bad / f.name).write_bytes(f.read_bytes())
    config = bad / "config.yaml"
    config.write_text(config.read_text().replace("d_model: 32", "d_model: 64"))
    with pytest.raises(StartupError, match="does not match this code.*d_model"):
        PlannerNode("bad_model", **graph.node_kwargs({"checkpoint": str(bad)}))


@pytest.mark.slow
def test_planner_node_exits_with_one_fatal_line_without_a_model(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from m2diffuser_ros.ros.graph import DISCOVERY_ENV, isolated_domain_id

    exe = Path(sys.executable).parent / "planner_node"
    env = dict(os.environ, ROS_DOMAIN_ID=str(isolated_domain_id(offset=11)), **DISCOVERY_ENV)
    start = time.monotonic()
    result = subprocess.run([str(exe), "--ros-args", "-p", f"checkpoint:={tmp_path / 'absent'}"], env=env,
                            capture_output=True, text=True, timeout=120)
    lines = [line for line in (result.stdout + result.stderr).splitlines() if line.strip()]
    assert result.returncode == 1, lines
    assert len(lines) == 1 and "[FATAL]" in lines[0] and "cannot start: checkpoint" in lines[0], lines
    assert time.monotonic() - start < 60


def test_vicon_standin_noise_latency_and_transform(graph):
    from geometry_msgs.msg import TransformStamped

    vicon = graph.add(ViconStandin("vicon_noisy", **graph.node_kwargs({
        "odom_topic": "/noisy/odom", "trajectory_topic": "/noisy/follow", "position_noise_m": 0.01,
        "yaw_noise_rad": 0.02, "latency_s": 0.3, "rate_hz": 100.0, "publish_transform": True,
        "transform_topic": "/noisy/transform", "initial_pose": [2.0, -1.0, 0.5]})))
    odom = Inbox(graph, Odometry, "/noisy/odom")
    transforms = Inbox(graph, TransformStamped, "/noisy/transform")
    odom.wait(60, 20.0, "noisy poses")
    transforms.wait(5, 10.0, "transforms")
    with odom._lock:
        msgs = list(odom.messages[-50:])
    received = now_ns(graph)
    xs = np.array([m.pose.pose.position.x for m in msgs])
    lag = (received - (msgs[-1].header.stamp.sec * NS + msgs[-1].header.stamp.nanosec)) / NS
    assert 0.3 <= lag < 1.0, lag
    assert 0.005 < xs.std() < 0.02 and abs(xs.mean() - 2.0) < 0.01
    assert msgs[-1].header.frame_id == "world" and msgs[-1].child_frame_id == "base_link"
    assert transforms.last.child_frame_id == "base_link" and abs(transforms.last.transform.translation.y + 1.0) < 0.1
    graph.remove(vicon)


def test_pose_stamped_input_is_selectable(graph, checkpoint):
    node = graph.add(PlannerNode("pose_stamped_planner", **graph.node_kwargs({
        "checkpoint": str(checkpoint), "warmup": False, "pose.type": "pose_stamped", "pose.topic": "/ps/pose",
        "scan.topic": "/ps/points", **FAST})))
    publisher = graph.client.create_publisher(PoseStamped, "/ps/pose", 10)
    wait_for(lambda: publisher.get_subscription_count() > 0, 10.0, "the PoseStamped subscription")
    msg = PoseStamped()
    msg.header.frame_id = "world"
    msg.pose.orientation.w = 1.0
    publisher.publish(msg)
    wait_for(lambda: node.pose.count > 0, 10.0, "the PoseStamped at the planner")
    assert "no scan received yet on /ps/points" in graph.call("/pose_stamped_planner/plan_goal", Trigger).message
    assert node.planner.config.threads == 1  # the node's own default: one torch thread beside the executor's
    graph.remove(node)


@pytest.mark.slow
def test_m2diffuser_sim_runs_the_three_nodes_in_one_process(checkpoint, tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    from support.processes import interrupt

    from m2diffuser_ros.ros.graph import DISCOVERY_ENV, isolated_domain_id

    domain = isolated_domain_id(offset=17)
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), **DISCOVERY_ENV)
    fast = [a for k, v in FAST.items() for a in ("-p", f"{k}:={v}")]
    command = [str(Path(sys.executable).parent / "m2diffuser-sim"), "--ros-args", "-p", f"checkpoint:={checkpoint}",
               "-p", "warmup:=false", *fast]
    log = (tmp_path / "sim.log").open("w")
    proc = subprocess.Popen(command, env=env, stdout=log, stderr=subprocess.STDOUT)
    graph = Graph(domain_id=domain)
    try:
        odom = Inbox(graph, Odometry, "/vicon/robot/odom")
        scans = Inbox(graph, PointCloud2, "/scene/points")
        odom.wait(5, 60.0, "poses from the sim's vicon_standin")
        scans.wait(1, 60.0, "a scan from the sim's scan_publisher")
        deadline = time.monotonic() + 30.0
        while True:  # the planner may start after the stand-ins: ask until it has both inputs
            response = graph.call("/planner_node/plan_grasp", Trigger, timeout=120.0)
            if not response.message.startswith(("no scan received", "no base pose received")):
                break
            assert time.monotonic() < deadline, response.message
            time.sleep(0.5)
        # the shipped thresholds refuse an untrained network's plans: a real, planned answer
        assert not response.success and response.message.startswith("no valid trajectory: failed: "), response.message
    finally:
        graph.close()
        code = interrupt(proc)
        log.close()
    assert code == 0, (tmp_path / "sim.log").read_text()[-3000:]
