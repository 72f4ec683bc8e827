"""Scans of a real depth camera's size over DDS, with planner_node in a process of its own as on the robot.

A 200k-point labelled PointCloud2 is 3.2 MB, hundreds of DDS fragments: the scan subscription must
get it whole right after start-up and keep taking the stream while it plans. The planner is the small
UNTRAINED checkpoint with open validity thresholds (every plan publishes; the node's mechanics, not
planning quality). The response names the scan it planned on ("scan stamped S.N (...)").
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml
from sensor_msgs.msg import PointCloud2, PointField
from std_srvs.srv import Trigger
from support.processes import interrupt

from m2diffuser_ros.planner.validity import open_validity_parameters
from m2diffuser_ros.ros.graph import wait_for
from m2diffuser_ros.ros.qos import stream_qos
from m2diffuser_ros.ros.vicon_standin import ViconStandin
from m2diffuser_ros.scene.pointcloud import encode_pointcloud2, fill_message
from m2diffuser_ros.scene.synthetic import DEMO_POSE, make_demo_scene
from m2diffuser_ros.tools.fixtures import tiny_checkpoint
from m2diffuser_ros.units import NS_PER_S, stamp_to_ns

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BIN = Path(sys.executable).parent
SCAN_POINTS = 200_000
FAST = {"planner.num_candidates": 2, "planner.guidance.refine_steps": 0, "planner.guidance.inner_steps": 1,
        "planner.guidance.scale": 1.0, "planner.guidance.grad_clip": 0.1, "planner.validity.surface_points": 256,
        "planner.polish.end_iterations": 10, "planner.polish.trajectory_iterations": 0,
        # a 2-core machine under a full test run stalls processes for a second or two; the age refusal of the
        # scan is what these tests watch, at its shipped 5 s
        "pose.max_age_s": 5.0, **open_validity_parameters()}
STAMP = re.compile(r"scan stamped (\d+)\.(\d{9}) \((\d+) points, (-?[\d.]+) s old at the request\)")


def nested(flat: dict) -> dict:
    """{"a.b": 1} -> {"a": {"b": 1}} (a ROS parameter file's layout)."""
    out: dict = {}
    for key, value in flat.items():
        *head, last = key.split(".")
        level = out
        for part in head:
            level = level.setdefault(part, {})
        level[last] = value
    return out


def used_scan(message: str) -> tuple[int, int, float]:
    """(stamp ns, points, age at the request s) of the scan a successful response planned on."""
    match = STAMP.search(message)
    assert match, f"the response does not name its scan: {message}"
    sec, nsec, points, age = match.groups()
    return int(sec) * NS_PER_S + int(nsec), int(points), float(age)


@pytest.fixture(scope="module")
def world(graph, tmp_path_factory):
    """The motion capture (in this process) and the planner's parameter file."""
    folder = tmp_path_factory.mktemp("ros_scans")
    params = {"checkpoint": str(tiny_checkpoint(folder / "tiny")), "warmup": False, **FAST}
    path = folder / "planner_node.yaml"
    path.write_text(yaml.safe_dump({"planner_node": {"ros__parameters": nested(params)}}))
    vicon = graph.add(ViconStandin(**graph.node_kwargs({"playback_rate": 60.0})))
    return {"params": path, "vicon": vicon, "folder": folder}


def start(graph, world, name: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(graph.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = open(world["folder"] / f"{name}.log", "a")
    return subprocess.Popen([str(BIN / name), *args], env=env, stdout=log, stderr=subprocess.STDOUT)


def planner_process(graph, world) -> subprocess.Popen:
    return start(graph, world, "planner_node", "--ros-args", "--params-file", str(world["params"]))


def wait_for_service(graph, service: str, proc: subprocess.Popen, timeout: float = 180.0) -> None:
    client = graph.client.create_client(Trigger, service)
    try:
        deadline = time.monotonic() + timeout
        while not client.wait_for_service(timeout_sec=1.0):
            assert proc.poll() is None, f"the planner process exited with {proc.returncode}"
            assert time.monotonic() < deadline, f"{service} did not come up in {timeout:.0f} s"
    finally:
        graph.client.destroy_client(client)


def test_the_first_request_after_start_up_plans_on_a_200k_point_scan_published_just_before(graph, world):
    points, labels = make_demo_scene(n_points=SCAN_POINTS)
    cloud = encode_pointcloud2(points, labels, frame_id=DEMO_POSE.frame_id)
    msg = fill_message(cloud, PointCloud2(), PointField)
    publisher = graph.client.create_publisher(PointCloud2, "/scene/points", stream_qos("reliable", 1))
    results = []
    for restart in range(5):
        proc = planner_process(graph, world)
        try:
            wait_for_service(graph, "/planner_node/plan_grasp", proc)
            wait_for(lambda: publisher.get_subscription_count() > 0, 20.0, "the planner's scan subscription")
            msg.header.stamp = graph.client.get_clock().now().to_msg()
            publisher.publish(msg)  # then at once the request: the scan may still be in transit
            response = graph.call("/planner_node/plan_grasp", Trigger, timeout=120.0)
            assert response.success, f"restart {restart}: {response.message}"
            stamp_ns, count, _ = used_scan(response.message)
            results.append((stamp_ns == stamp_to_ns(msg.header.stamp), count))
        finally:
            code = interrupt(proc)
        assert code == 0, f"planner_node exited with {code}"
    assert results == [(True, len(points))] * 5, results


def test_back_to_back_requests_with_scans_at_10_hz_are_never_refused_for_a_stale_scan(graph, world):
    """As many requests as M2D_SCAN_REQUESTS (default 10; 50 for the issue's figure), each as soon as the last
    is answered, while scan_publisher sends 200k points at 10 Hz."""
    requests = int(os.environ.get("M2D_SCAN_REQUESTS", "10"))
    scans = start(graph, world, "scan_publisher", "--ros-args", "-p", "source:=synthetic", "-p",
                  f"n_points:={SCAN_POINTS}", "-p", "rate_hz:=10.0", "-p", "topic:=/scene/points")
    seen: list[int] = []
    graph.client.create_subscription(PointCloud2, "/scene/points", lambda m: seen.append(stamp_to_ns(m.header.stamp)),
                                     stream_qos("reliable", 1))
    proc = planner_process(graph, world)
    try:
        wait_for_service(graph, "/planner_node/plan_grasp", proc)
        wait_for(lambda: len(seen) > 0, 30.0, "the scan stream")
        refused, ages, previous = [], [], 0
        for k in range(requests):
            before = seen[-1]  # published before this request: the request must plan on it or a newer one
            response = graph.call("/planner_node/plan_grasp", Trigger, timeout=180.0)
            if not response.success:
                refused.append(f"{k}: {response.message}")
                continue
            stamp_ns, count, age = used_scan(response.message)
            assert count >= SCAN_POINTS * 0.9 and stamp_ns >= before and stamp_ns > previous, (k, response.message)
            ages.append(age)
            previous = stamp_ns
        stale = [r for r in refused if "too old" in r or "no scan" in r]
        print(f"{requests} requests: {len(refused)} refused ({len(stale)} for a stale or missing scan); scan age at "
              f"the request max {max(ages, default=0):.2f} s")
        assert not stale and not refused, refused
        assert max(ages) <= 1.0, ages
    finally:
        codes = interrupt(proc), interrupt(scans)
    assert codes[0] == 0, f"planner_node exited with {codes[0]}"
