"""The README's example over DDS: the shipped model, the stand-ins' default scene, `plan_grasp` answered with a
published plan on the first call after start-up, for five planner seeds.

scan_publisher and vicon_standin run in processes of their own with their shipped parameter files, as the
launch file starts them. For every seed planner_node is started afresh with its shipped parameter file and
``planner.seed`` set, and asked once; vicon_standin too (it moves its base along a published plan, so the
next seed would start where the last plan ended).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from std_srvs.srv import Trigger
from support.processes import interrupt
from trajectory_msgs.msg import JointTrajectory

from m2diffuser_ros.resources import DEFAULT_CHECKPOINT, config_dir, resolve_checkpoint
from m2diffuser_ros.ros.graph import Graph, Inbox
from m2diffuser_ros.ros.qos import latched_qos

pytestmark = [pytest.mark.ros, pytest.mark.slow]

BIN = Path(sys.executable).parent
SEEDS = range(5)


def start(graph: Graph, folder: Path, name: str, *args: str) -> subprocess.Popen:
    env = dict(os.environ, ROS_DOMAIN_ID=str(graph.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    log = open(folder / f"{name}.log", "a")
    return subprocess.Popen([str(BIN / name), "--ros-args", "--params-file", str(config_dir() / f"{name}.yaml"),
                             *args], env=env, stdout=log, stderr=subprocess.STDOUT)


def ask_first(graph: Graph, proc: subprocess.Popen, timeout: float = 240.0):
    """The first answer of a fresh planner_node that has both inputs (asked again only while it has none)."""
    deadline = time.monotonic() + timeout
    while True:
        assert proc.poll() is None, f"planner_node exited with {proc.returncode}"
        response = graph.call("/planner_node/plan_grasp", Trigger, timeout=timeout)
        if not response.message.startswith(("no scan received", "no base pose received")):
            return response
        assert time.monotonic() < deadline, "planner_node did not answer with both inputs"
        time.sleep(0.5)


@pytest.mark.skipif(not (resolve_checkpoint(DEFAULT_CHECKPOINT) / "model.safetensors").is_file(),
                    reason="the shipped model is not in this checkout")
def test_plan_grasp_on_the_default_scene_publishes_on_the_first_call_for_five_seeds(tmp_path):
    graph = Graph()
    scans = start(graph, tmp_path, "scan_publisher")
    answers = []
    try:
        trajectories = Inbox(graph, JointTrajectory, "/planner_node/trajectory", latched_qos())
        for seed in SEEDS:
            vicon = start(graph, tmp_path, "vicon_standin")
            proc = start(graph, tmp_path, "planner_node", "-p", f"planner.seed:={seed}")
            try:
                before = len(trajectories.messages)
                response = ask_first(graph, proc)
                answers.append((seed, response.success, response.message))
                if response.success:
                    trajectories.wait(before + 1, 30.0, f"the published trajectory of seed {seed}")
            finally:
                assert interrupt(proc) == 0
                interrupt(vicon)
    finally:
        interrupt(scans)
        graph.close()
    assert all(ok for _, ok, _ in answers), "\n".join(f"seed {s}: {m}" for s, ok, m in answers if not ok)
