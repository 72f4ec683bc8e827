"""Shared fixtures: one RobotModel per test session (building the chain takes ~0.1 s); one DDS graph per ROS
test module (``graph``), which must end without errors."""

import pytest
import torch


@pytest.fixture(scope="session")
def robot():
    from m2diffuser_ros.robot import RobotModel

    return RobotModel()


@pytest.fixture(autouse=True)
def _deterministic_torch():
    torch.manual_seed(0)
    yield


@pytest.fixture(scope="module")
def graph():
    """An in-process DDS graph (ros/graph.py) for one test module; it must have logged no error."""
    from m2diffuser_ros.ros.graph import Graph

    g = Graph()
    yield g
    g.close()
    assert not g.errors, g.errors
