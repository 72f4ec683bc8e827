"""OMPL RRTConnect + path simplification: the classical planner a ROS user reaches for (MoveIt's default).

Plans in the 10-D joint space (base x, y, yaw + arm, bounds = the planning limits) from q0 to a
given goal configuration (the expert's IK solution), with the collision model it is handed
(by default the diffuser's own: the scan SDF at the planner's dense robot points with its
tolerance, the floor, self-collision). Edges are checked in one batched forward-kinematics call per
edge (states at most ``resolution`` apart per joint), through a Python MotionValidator. The
simplified path is resampled to H waypoints evenly in step-limit units, so it can be scored like
every other method. Needs the ``ompl`` wheel (requirements.txt); ``available()`` says whether it
imports.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch

from ..robot import DOF, RobotModel
from .collision import CollisionModel
from .config import OMPLConfig


def available() -> bool:
    """Whether the OMPL Python bindings import."""
    try:
        from ompl import base, geometric  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass
class OMPLResult:
    """trajectory (H, 10) or None when no exact path was found (RRTConnect's "Approximate solution",
    a path that stops short of the goal, is a failure); status: OMPL's planner status (or why it
    never ran); planning_s / simplify_s: seconds; states_checked: configurations collision-checked."""

    trajectory: np.ndarray | None
    status: str
    planning_s: float
    simplify_s: float
    states_checked: int

    @property
    def solved(self) -> bool:
        return self.trajectory is not None


class ConfigurationChecker:
    """Batched validity of configurations (n, 10): in limits, free of the scene and of self-collision."""

    def __init__(self, robot: RobotModel, model: CollisionModel, surface_points: int, tolerance: float,
                 self_tolerance: float):
        self.robot, self.model = robot, model
        self.surface_points, self.tolerance, self.self_tolerance = surface_points, tolerance, self_tolerance
        lim = robot.joint_limits(torch.float64)
        self.lower, self.upper = lim[:, 0], lim[:, 1]
        self.checked = 0

    def valid(self, q: torch.Tensor) -> torch.Tensor:
        """(n,) bool for configurations q (n, 10) float64."""
        self.checked += q.shape[0]
        with torch.no_grad():
            inside = ((q >= self.lower) & (q <= self.upper)).all(-1)
            poses = self.robot.link_poses(q)
            surf = self.robot.surface_points(q, self.surface_points, poses=poses)
            free = self.model.robot_distance(self.robot, surf).min(-1).values >= -self.tolerance
            self_free = self.robot.self_collision_distance(q, poses=poses) >= -self.self_tolerance
        return inside & free & self_free

    def segment_valid(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        """Whether every state on the straight segment a -> b (at most ``resolution`` apart per joint) is valid."""
        n = max(2, int(np.ceil(np.abs(b - a).max() / resolution)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        return bool(self.valid(torch.as_tensor(a + s * (b - a))).all())


def resample_waypoints(path: np.ndarray, horizon: int, step_limits: np.ndarray) -> np.ndarray:
    """H waypoints along a piecewise-linear joint path (K, 10), evenly spaced in step-limit units
    (the largest |Δq_j| / step_j of a segment is its length), first and last kept exactly."""
    path = np.asarray(path, np.float64)
    if len(path) == 1:
        return np.repeat(path, horizon, axis=0)
    seg = (np.abs(np.diff(path, axis=0)) / step_limits).max(-1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 0:
        return np.repeat(path[:1], horizon, axis=0)
    t = np.linspace(0.0, s[-1], horizon)
    out = np.stack([np.interp(t, s, path[:, j]) for j in range(path.shape[1])], -1)
    out[0], out[-1] = path[0], path[-1]
    return out


_SEEDED = False


class OMPLPlanner:
    """RRTConnect from q0 to q_goal under a ConfigurationChecker; ``plan`` returns an OMPLResult."""

    def __init__(self, robot: RobotModel, config: OMPLConfig | None = None, horizon: int = 50):
        if not available():
            raise RuntimeError("the OMPL Python bindings are not installed: pip install ompl==2.0.1 (see requirements.txt)")
        self.robot, self.config, self.horizon = robot, config or OMPLConfig(), horizon
        self.step_limits = robot.step_limits(torch.float64).numpy()

    def plan(self, q0: np.ndarray, q_goal: np.ndarray, checker: ConfigurationChecker, seed: int = 0) -> OMPLResult:
        from ompl import base as ob
        from ompl import geometric as og
        from ompl import util as ou

        global _SEEDED
        if not _SEEDED:  # OMPL's seed is process-global and only takes effect before the first sampler exists
            ou.setLogLevel(ou.LogLevel.LOG_NONE)
            ou.RNG.setSeed(int(seed) % 2**31 + 1)
            _SEEDED = True
        cfg = self.config
        q0, q_goal = (np.asarray(v, np.float64).reshape(DOF) for v in (q0, q_goal))
        ends = checker.valid(torch.as_tensor(np.stack([q0, q_goal])))
        if not bool(ends[0]) or not bool(ends[1]):
            what = "start" if not bool(ends[0]) else "goal"
            return OMPLResult(None, f"invalid {what} configuration under the collision model", 0.0, 0.0, checker.checked)

        space = ob.RealVectorStateSpace(DOF)
        bounds = ob.RealVectorBounds(DOF)
        lim = self.robot.joint_limits(torch.float64).numpy()
        for j in range(DOF):
            bounds.setLow(j, float(lim[j, 0]))
            bounds.setHigh(j, float(lim[j, 1]))
        space.setBounds(bounds)
        setup = og.SimpleSetup(space)
        si = setup.getSpaceInformation()

        def as_array(state) -> np.ndarray:
            return np.array([state[j] for j in range(DOF)])

        setup.setStateValidityChecker(lambda s: bool(checker.valid(torch.as_tensor(as_array(s)[None]))[0]))
        resolution = cfg.resolution

        class BatchedMotionValidator(ob.MotionValidator):
            def checkMotion(self, a, b):  # noqa: N802 (OMPL's name)
                return checker.segment_valid(as_array(a), as_array(b), resolution)

        validator = BatchedMotionValidator(si)
        si.setMotionValidator(validator)
        start, goal = si.allocState(), si.allocState()
        for j in range(DOF):
            start[j], goal[j] = float(q0[j]), float(q_goal[j])
        setup.setStartAndGoalStates(start, goal)
        planner = og.RRTConnect(si)
        planner.setRange(cfg.range)
        setup.setPlanner(planner)
        t0 = time.perf_counter()
        status = setup.solve(cfg.time_limit_s)
        planning_s = time.perf_counter() - t0
        if not setup.haveExactSolutionPath():
            return OMPLResult(None, str(status.asString()), planning_s, 0.0, checker.checked)
        t1 = time.perf_counter()
        path = setup.getSolutionPath()
        if cfg.simplify_time_s > 0:
            # SimpleSetup.simplifySolution runs one full round whatever its budget (30 s and more with a
            # Python collision checker); the simplifier itself can stop at the budget
            setup.getPathSimplifier().simplify(path, cfg.simplify_time_s, False)
        simplify_s = time.perf_counter() - t1
        states = np.stack([as_array(path.getState(k)) for k in range(path.getStateCount())])
        states[0], states[-1] = q0, q_goal
        traj = resample_waypoints(states, self.horizon, self.step_limits)
        return OMPLResult(traj, str(status.asString()), planning_s, simplify_s, checker.checked)
