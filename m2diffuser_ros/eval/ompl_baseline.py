"""The OMPL baseline: RRTConnect + simplification (planner/rrt.py) to a given goal configuration.

Plans in the 10-D joint space (base x, y, yaw + arm, bounds = the planning limits) from q0 to a
given goal configuration (the expert's IK solution), with the collision model it is handed
(by default the diffuser's own: the scan SDF at the planner's dense robot points with its
tolerance, the floor, self-collision). The simplified path is resampled to H waypoints evenly in
step-limit units, so it can be scored like every other method.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..planner.rrt import CountingValidity, RRTConfig, RRTResult, available, resample_waypoints, rrt_connect
from ..robot import RobotModel
from .collision import CollisionModel
from .config import OMPLConfig

__all__ = ["ConfigurationChecker", "OMPLPlanner", "OMPLResult", "available", "resample_waypoints"]


@dataclass
class OMPLResult(RRTResult):
    """RRTConnect's result (planner/rrt.py) with ``trajectory``: its path resampled to H waypoints, or None."""

    trajectory: np.ndarray | None = None


class ConfigurationChecker(CountingValidity):
    """Batched validity of configurations (n, 10): in limits, free of the scene and of self-collision."""

    def __init__(self, robot: RobotModel, model: CollisionModel, surface_points: int, tolerance: float,
                 self_tolerance: float):
        self.robot, self.model = robot, model
        self.surface_points, self.tolerance, self.self_tolerance = surface_points, tolerance, self_tolerance
        lim = robot.joint_limits(torch.float64)
        self.lower, self.upper = lim[:, 0], lim[:, 1]
        super().__init__(self._free)

    def _free(self, q: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            inside = ((q >= self.lower) & (q <= self.upper)).all(-1)
            poses = self.robot.link_poses(q)
            surf = self.robot.surface_points(q, self.surface_points, poses=poses)
            free = self.model.robot_distance(self.robot, surf).min(-1).values >= -self.tolerance
            self_free = self.robot.self_collision_distance(q, poses=poses) >= -self.self_tolerance
        return inside & free & self_free

    def valid(self, q: torch.Tensor) -> torch.Tensor:
        """(n,) bool for configurations q (n, 10) float64."""
        return self(q)


class OMPLPlanner:
    """RRTConnect from q0 to q_goal under a ConfigurationChecker; ``plan`` returns an OMPLResult."""

    def __init__(self, robot: RobotModel, config: OMPLConfig | None = None, horizon: int = 50):
        if not available():
            raise RuntimeError("the OMPL Python bindings are not installed: pip install ompl==2.0.1 (see requirements.txt)")
        self.robot, self.config, self.horizon = robot, config or OMPLConfig(), horizon
        self.step_limits = robot.step_limits(torch.float64).numpy()

    def plan(self, q0: np.ndarray, q_goal: np.ndarray, checker: ConfigurationChecker, seed: int = 0) -> OMPLResult:
        cfg = self.config
        rrt = RRTConfig(cfg.time_limit_s, cfg.simplify_time_s, cfg.range, cfg.resolution)
        result = rrt_connect(self.robot.joint_limits(torch.float64).numpy(), q0, q_goal, checker, rrt, seed)
        traj = None if result.path is None else resample_waypoints(result.path, self.horizon, self.step_limits)
        return OMPLResult(result.path, result.status, result.planning_s, result.simplify_s, result.states_checked, traj)
