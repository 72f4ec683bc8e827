"""The colcon-built planner_node runs the way `ros2 run m2diffuser_ros planner_node` runs it.

Resolved with m2diffuser_ros.resources.find_executable after `source install/setup.bash`, started with
the shipped config/planner_node.yaml from share/, seen to come up (its services answer and its
parameters are the file's), then stopped with SIGINT. Without a shipped model in models/ the
checkpoint parameter points at a small UNTRAINED one (start-up mechanics only).
"""

import os
import subprocess
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.srv import GetParameters
from std_srvs.srv import Trigger
from support.processes import interrupt
from test_colcon_build import colcon_install, in_sourced_workspace  # noqa: F401  (module fixture)

from m2diffuser_ros.ros.graph import DISCOVERY_ENV, Graph, isolated_domain_id
from m2diffuser_ros.tools.fixtures import tiny_checkpoint

REPO = Path(__file__).resolve().parent.parent
SHIPPED_MODEL = REPO / "models" / "m2diffuser_cpu"

pytestmark = [pytest.mark.slow, pytest.mark.ros]


def resolve(ws: Path, code: str) -> str:
    result = in_sourced_workspace(ws, f"python -c '{code}'")
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout.strip()


def test_colcon_built_planner_node_runs_like_ros2_run(colcon_install, tmp_path):  # noqa: F811
    ws = colcon_install
    exe = resolve(ws, 'from m2diffuser_ros.resources import find_executable; print(find_executable("planner_node"))')
    share = Path(resolve(ws, "from m2diffuser_ros.resources import package_share; print(package_share())"))
    assert Path(exe) == ws / "install" / "m2diffuser_ros" / "lib" / "m2diffuser_ros" / "planner_node"
    params_file = share / "config" / "planner_node.yaml"
    shipped = yaml.safe_load(params_file.read_text())["planner_node"]["ros__parameters"]
    extra = "" if SHIPPED_MODEL.is_dir() else f"-p checkpoint:={tiny_checkpoint(tmp_path / 'tiny')}"
    domain = isolated_domain_id(offset=29)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    env.update(DISCOVERY_ENV, ROS_DOMAIN_ID=str(domain), PATH=f"{Path(os.sys.executable).parent}:{env['PATH']}")
    # from the source checkout, as a user would: the relative default checkpoint is found there
    command = (f"source install/setup.bash && cd src/m2diffuser_ros && "
               f"exec {exe} --ros-args --params-file {params_file} {extra}")
    log = (tmp_path / "planner_node.log").open("w")
    proc = subprocess.Popen(["bash", "-c", command], cwd=ws, env=env, stdout=log, stderr=subprocess.STDOUT)
    graph = Graph(domain_id=domain)
    try:
        response = graph.call("/planner_node/plan_grasp", Trigger, timeout=120.0)
        assert not response.success
        assert response.message.startswith(f"no scan received yet on {shipped['scan']['topic']} (sensor_msgs/PointCloud2)")
        request = GetParameters.Request(names=["scan.topic", "output.arm_topic", "pose.type", "planner.num_candidates"])
        values = graph.call("/planner_node/get_parameters", GetParameters, request, timeout=30.0).values
        assert [values[0].string_value, values[1].string_value, values[2].string_value, values[3].integer_value] == [
            shipped["scan"]["topic"], shipped["output"]["arm_topic"], shipped["pose"]["type"],
            shipped["planner"]["num_candidates"]]
    finally:
        graph.close()
        code = interrupt(proc)
        log.close()
    output = (tmp_path / "planner_node.log").read_text()
    assert code == 0, f"exit {code}:\n{output[-3000:]}"
    assert "ready:" in output and "warm-up plan done" in output, output[-3000:]
