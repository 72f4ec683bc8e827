"""Shared fixtures: one RobotModel per test session (building the chain takes ~0.1 s)."""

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
