"""OMPL RRTConnect + path simplification in the 10-D joint space, over any batched state checker.

The classical planner a ROS user reaches for (MoveIt's default). States are checked by a callable
``valid(q (n, 10) float64) -> (n,) bool``; an edge is checked in one batched call over states at most
``resolution`` apart per joint (a Python MotionValidator). The simplified path is resampled to a given
number of waypoints evenly in step-limit units. Used by the planner's plan B (planner/fallback.py) and
by the evaluation's OMPL baseline. Needs the ``ompl`` wheel (requirements.txt); ``available()`` says
whether it imports.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from ..robot import DOF

StateValidity = Callable[[torch.Tensor], torch.Tensor]  # q (n, 10) float64 -> (n,) bool


def available() -> bool:
    """Whether the OMPL Python bindings import."""
    try:
        from ompl import base, geometric  # noqa: F401
    except ImportError:
        return False
    return True


@dataclass(frozen=True)
class RRTConfig:
    """time_limit_s / simplify_time_s: planning and simplification budgets (s). range: RRTConnect's
    largest extension (joint units, m and rad mixed as in the state space). resolution: largest per-joint
    change between two checked states along an edge (0.02 rad moves the gripper about 2 cm at full reach).
    max_states: the search also stops after checking this many states (0: time alone), so that a plan does
    not depend on how busy the CPU is (about 5,000 states per second of one core at 1,024 robot points)."""

    time_limit_s: float = 10.0
    simplify_time_s: float = 1.0
    range: float = 1.0
    resolution: float = 0.02
    max_states: int = 0

    def __post_init__(self):
        if not (self.time_limit_s > 0 and self.simplify_time_s >= 0 and self.range > 0 and self.resolution > 0
                and self.max_states >= 0):
            raise ValueError(f"invalid RRTConfig {self}")


@dataclass
class RRTResult:
    """path (K, 10) of the simplified solution's states, or None when no exact path was found
    (RRTConnect's "Approximate solution", a path that stops short of the goal, is a failure); status:
    OMPL's planner status (or why it never ran); planning_s / simplify_s: seconds; states_checked."""

    path: np.ndarray | None
    status: str
    planning_s: float
    simplify_s: float
    states_checked: int

    @property
    def solved(self) -> bool:
        return self.path is not None


class CountingValidity:
    """A StateValidity that counts the states it checked, with the batched edge check."""

    def __init__(self, valid: StateValidity):
        self._valid, self.checked = valid, 0

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        self.checked += q.shape[0]
        return self._valid(q)

    def segment_valid(self, a: np.ndarray, b: np.ndarray, resolution: float) -> bool:
        """Whether every state on the straight segment a -> b (at most ``resolution`` apart per joint) is valid."""
        n = max(2, int(np.ceil(np.abs(b - a).max() / resolution)) + 1)
        s = np.linspace(0.0, 1.0, n)[:, None]
        return bool(self(torch.as_tensor(a + s * (b - a))).all())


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


def path_length_steps(path: np.ndarray, step_limits: np.ndarray) -> float:
    """Length of a joint path (K, 10) in step-limit units (the waypoint steps it needs at the least)."""
    return float((np.abs(np.diff(np.asarray(path, np.float64), axis=0)) / step_limits).max(-1).sum())


_SEEDED = False


def rrt_connect(joint_limits: np.ndarray, q_start: np.ndarray, q_goal: np.ndarray, valid: StateValidity,
                config: RRTConfig, seed: int = 0) -> RRTResult:
    """RRTConnect from q_start to q_goal (10,) within joint_limits (10, 2), states checked by ``valid``."""
    from ompl import base as ob
    from ompl import geometric as og
    from ompl import util as ou

    global _SEEDED
    if not _SEEDED:  # OMPL's seed is process-global and only takes effect before the first sampler exists
        ou.setLogLevel(ou.LogLevel.LOG_NONE)
        ou.RNG.setSeed(int(seed) % 2**31 + 1)
        _SEEDED = True
    checker = valid if isinstance(valid, CountingValidity) else CountingValidity(valid)
    q_start, q_goal = (np.asarray(v, np.float64).reshape(DOF) for v in (q_start, q_goal))
    ends = checker(torch.as_tensor(np.stack([q_start, q_goal])))
    if not bool(ends[0]) or not bool(ends[1]):
        what = "start" if not bool(ends[0]) else "goal"
        return RRTResult(None, f"invalid {what} configuration under the collision model", 0.0, 0.0, checker.checked)

    space = ob.RealVectorStateSpace(DOF)
    bounds = ob.RealVectorBounds(DOF)
    for j in range(DOF):
        bounds.setLow(j, float(joint_limits[j, 0]))
        bounds.setHigh(j, float(joint_limits[j, 1]))
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    si = setup.getSpaceInformation()

    def as_array(state) -> np.ndarray:
        return np.array([state[j] for j in range(DOF)])

    setup.setStateValidityChecker(lambda s: bool(checker(torch.as_tensor(as_array(s)[None]))[0]))
    resolution = config.resolution

    class BatchedMotionValidator(ob.MotionValidator):
        def checkMotion(self, a, b):  # noqa: N802 (OMPL's name)
            return checker.segment_valid(as_array(a), as_array(b), resolution)

    validator = BatchedMotionValidator(si)
    si.setMotionValidator(validator)
    start, goal = si.allocState(), si.allocState()
    for j in range(DOF):
        start[j], goal[j] = float(q_start[j]), float(q_goal[j])
    setup.setStartAndGoalStates(start, goal)
    planner = og.RRTConnect(si)
    planner.setRange(config.range)
    setup.setPlanner(planner)
    t0 = time.perf_counter()
    deadline, first = t0 + config.time_limit_s, checker.checked

    def done() -> bool:
        return time.perf_counter() >= deadline or bool(config.max_states and checker.checked - first >= config.max_states)

    status = setup.solve(ob.PlannerTerminationCondition(done))
    planning_s = time.perf_counter() - t0
    if not setup.haveExactSolutionPath():
        return RRTResult(None, str(status.asString()), planning_s, 0.0, checker.checked)
    t1 = time.perf_counter()
    path = setup.getSolutionPath()
    if config.simplify_time_s > 0:
        # SimpleSetup.simplifySolution runs one full round whatever its budget (30 s and more with a
        # Python collision checker); the simplifier itself can stop at the budget
        setup.getPathSimplifier().simplify(path, config.simplify_time_s, False)
    simplify_s = time.perf_counter() - t1
    states = np.stack([as_array(path.getState(k)) for k in range(path.getStateCount())])
    states[0], states[-1] = q_start, q_goal
    return RRTResult(states, str(status.asString()), planning_s, simplify_s, checker.checked)
