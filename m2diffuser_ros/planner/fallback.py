"""Plan B: what the planner tries when no sampled candidate is valid.

1. **Repair**: the best few failing candidates are polished again, their whole trajectory against
   denser robot points than the guidance's (``repair_surface_points``), then checked.
2. **Fallback**: OMPL RRTConnect (planner/rrt.py) in the scan, from q0 to the end of the best
   candidates whose end already meets the task (or, when none leads anywhere, to other solutions of the
   task's pose near them, ``new_ends``): for grasping to the first waypoint of the approach
   line, for placement to the first of the descent, whose last waypoints are kept as sampled. The path
   is shortcut by OMPL's simplifier, resampled evenly in step-limit units, and judged by the same
   validity check as every candidate.

``ScanStateChecker`` is the validity check's collision part for single configurations: the scan SDF at
the dense robot points with the validity's clearance and the floor, self-collision, the joint limits,
and for placement the held object's points.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np
import torch

from ..guidance.config import GuidanceConfig
from ..guidance.terms import held_object_distance, scene_distance
from ..robot import RobotModel
from ..task_error import task_errors
from ..tasks import GoalTask, GraspTask, PlaceTask
from .polish import PolishConfig, approach_line, nearest_grasp_pose, polish, reach_tcp_poses, smoothstep_blend
from .rrt import RRTConfig, available, path_length_steps, resample_waypoints, rrt_connect
from .validity import CandidateReport, ObstacleTrees, ValidityConfig, base_clearance, check_candidates, exact_violation

TAIL_CONSTRAINTS = ("collision", "held_collision", "self_collision", "footprint", "approach_fingers")
TASK_CONSTRAINTS = ("goal_position", "goal_orientation", "grasp_position", "grasp_orientation", "grasp_fingers",
                    "place_overlap", "place_height", "place_tilt")


@dataclass(frozen=True)
class FallbackConfig:
    """repair: polish the failing candidates again. repair_candidates: how many (the best by validity, then
    cost). repair_iterations: Adam steps over the whole trajectory. repair_surface_points: robot points per
    waypoint for their collision cost. rrt: run OMPL RRTConnect when the repair fails. goals: end
    configurations tried (the best candidates whose end meets the task). time_limit_s: RRTConnect's budget
    per goal; max_states: its budget in checked states (about 5,000 per second of one core; the result then
    does not depend on the CPU's load); simplify_time_s: the shortcut's. range: RRTConnect's largest extension (joint
    units). resolution: the largest per-joint change between checked states along an edge (joint units). budget_s: plan B's whole time (the repair included); a goal is not started once
    it is spent. The two times are safety nets for a loaded CPU: on an idle one, max_states binds first.
    new_ends: when no candidate's end leads to a valid path (goal reaching and grasping), this many jittered
    copies of each end are moved onto the task's pose by damped least squares, and the free ones are tried as
    goals too (0: not). new_end_iterations: the damped least-squares steps of that."""

    repair: bool = True
    repair_candidates: int = 4
    repair_iterations: int = 20
    repair_surface_points: int = 256
    rrt: bool = True
    goals: int = 3
    time_limit_s: float = 10.0
    max_states: int = 6000
    simplify_time_s: float = 0.3
    range: float = 1.0
    resolution: float = 0.03
    budget_s: float = 20.0
    new_ends: int = 32
    new_end_iterations: int = 20

    def __post_init__(self):
        if min(self.repair_candidates, self.repair_iterations, self.goals, self.new_ends, self.new_end_iterations) < 0 \
                or self.repair_surface_points < 1:
            raise ValueError(f"fallback counts must be >= 0 and repair_surface_points >= 1, got {self}")
        if not (self.time_limit_s > 0 and self.max_states >= 0 and self.simplify_time_s >= 0 and self.range > 0 and self.resolution > 0
                and self.budget_s > 0):
            raise ValueError(f"fallback times, range and resolution must be > 0, got {self}")


@dataclass
class PlanBOutcome:
    """trajectories (K, H, 10) and their reports from plan B's stages, the stage that made a valid one
    ("repaired", "fallback" or "" when none), and a note of what each stage did."""

    trajectories: torch.Tensor | None
    reports: list[CandidateReport]
    path: str
    notes: list[str]


class ScanStateChecker:
    """Batched validity of configurations (n, 10) against the scan: in limits, the validity's clearance to
    the scan SDF and the floor at its dense points, no self-collision, and (placement, ``held``) the held
    object's clearance."""

    def __init__(self, robot: RobotModel, observation, task, config: ValidityConfig, held: bool = True):
        self.robot, self.observation, self.task, self.config = robot, observation, task, config
        self.held = held and isinstance(task, PlaceTask)
        lim = robot.joint_limits(torch.float64)
        self.lower, self.upper = lim[:, 0], lim[:, 1]

    def __call__(self, q: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        with torch.no_grad():
            q = q.to(torch.float32)
            inside = ((q >= self.lower - cfg.limit_tolerance) & (q <= self.upper + cfg.limit_tolerance)).all(-1)
            poses = self.robot.link_poses(q)
            points = self.robot.surface_points(q, cfg.surface_points, poses=poses)
            depth = scene_distance(self.observation.sdf, points, self.robot, cfg.floor_height).min(-1).values
            ok = inside & (depth >= -cfg.collision_tolerance)
            ok &= self.robot.self_collision_distance(q, poses=poses) >= -cfg.self_collision_tolerance
            footprint = base_clearance(self.robot, self.observation, q, cfg)
            if footprint is not None:
                ok &= torch.as_tensor(footprint >= cfg.footprint_clearance)
            if self.held:
                tcp = self.robot.tcp_pose(q, poses=poses)
                held = held_object_distance(self.observation.sdf, tcp, self.task, cfg.held_points, cfg.floor_height)
                ok &= held.min(-1).values >= -cfg.held_collision_tolerance
        return ok


def checked(robot: RobotModel, trajs: torch.Tensor, observation, task, validity: ValidityConfig,
            trees: ObstacleTrees | None = None) -> list[CandidateReport]:
    """check_candidates of trajs (K, H, 10), the valid ones also against the scan's points (``exact_violation``)."""
    reports = check_candidates(robot, trajs, observation, task, validity)
    trees = trees or ObstacleTrees(observation, task)
    for b, report in enumerate(reports):
        violation = exact_violation(robot, trajs[b], observation, task, validity, trees) if report.valid else None
        if violation is not None:
            report.violations.append(violation)
    return reports


def _task_met(report: CandidateReport) -> bool:
    return not any(v.constraint in TASK_CONSTRAINTS for v in report.violations)


def _failure_rank(report: CandidateReport) -> tuple:
    """Smaller is closer to valid: the task met first, then the fewest violations, then the least amount."""
    return (not _task_met(report), len(report.violations), sum(v.amount for v in report.violations))


def tail_length(task, polish_config: PolishConfig) -> int:
    """Waypoints at the end of a candidate that plan B keeps as sampled: the grasp's approach line and the
    placement's descent, with their first waypoint (where the fallback's path joins them)."""
    if isinstance(task, GraspTask):
        return polish_config.approach_waypoints
    if isinstance(task, PlaceTask):
        return polish_config.descent_waypoints
    return 0


def repair(robot: RobotModel, guidance: GuidanceConfig, polish_config: PolishConfig, config: FallbackConfig,
           trajs: torch.Tensor, order: list[int], observation, task, validity: ValidityConfig,
           trees: ObstacleTrees | None = None) -> tuple[torch.Tensor, list[CandidateReport]]:
    """The candidates ``order[:repair_candidates]`` of trajs (B, H, 10) polished again over the whole
    trajectory at ``repair_surface_points``; returns (K, H, 10) and their reports."""
    chosen = torch.as_tensor(order[:config.repair_candidates], device=trajs.device)
    cfg = replace(polish_config, end_iterations=0, trajectory_iterations=config.repair_iterations,
                  trajectory_surface_points=config.repair_surface_points)
    repaired, _ = polish(robot, guidance, cfg, trajs[chosen], observation, task)
    return repaired, checked(robot, repaired, observation, task, validity, trees)


def rrt_fallback(robot: RobotModel, config: FallbackConfig, trajs: torch.Tensor, reports: list[CandidateReport],
                 order: list[int], observation, task, validity: ValidityConfig, polish_config: PolishConfig,
                 deadline: float, seed: int, trees: ObstacleTrees | None = None) -> tuple[torch.Tensor | None, list[CandidateReport], list[str]]:
    """RRTConnect from q0 to waypoint H-1-keep of the best candidates whose end meets the task (at most
    ``goals``), their last ``keep`` waypoints kept; stops at the first valid trajectory or at ``deadline``
    (perf_counter). Returns (trajectories (K, H, 10) or None, their reports, notes)."""
    keep = tail_length(task, polish_config)
    horizon = trajs.shape[1]
    join = horizon - 1 - keep
    checker = ScanStateChecker(robot, observation, task, validity)
    step_limits = robot.step_limits(torch.float64).numpy()
    limits = robot.joint_limits(torch.float64).numpy()
    goals = [b for b in order if _task_met(reports[b])][:config.goals]
    if not goals:
        return None, [], ["no candidate's end meets the task"]
    q0 = trajs[0, 0].double().cpu().numpy()
    if not bool(checker(torch.as_tensor(q0[None]))[0]):
        return None, [], ["the start configuration is within the validity's clearance of the scan"]
    out, out_reports, notes = [], [], []

    def connect(label: str, traj: torch.Tensor) -> bool:
        """RRTConnect to waypoint ``join`` of traj (H, 10), its tail kept; True when the result is valid."""
        left = deadline - time.perf_counter()
        if left <= 0.05:
            notes.append("plan B's budget spent")
            return False
        tail = traj[join:].double().cpu()
        # the tail as the validity judges it (a grasp's approach near its target, a placement's object at rest)
        blocked = [v for v in check_candidates(robot, traj[None, join:], observation, task, validity)[0].violations
                   if v.constraint in TAIL_CONSTRAINTS]
        if blocked:
            notes.append(f"{label}: {'its last waypoints are' if keep else 'its end is'} not free: {blocked[0].message}")
            return False
        rrt = RRTConfig(min(config.time_limit_s, left), config.simplify_time_s, config.range, config.resolution,
                        config.max_states)
        result = rrt_connect(limits, q0, tail[0].numpy(), checker, rrt, seed)
        if not result.solved:
            notes.append(f"{label}: RRTConnect {result.status.lower()} in {result.planning_s:.2f} s")
            return False
        if path_length_steps(result.path, step_limits) > join:
            notes.append(f"{label}: the path needs more than the horizon's {join} steps")
            return False
        head = resample_waypoints(result.path, join + 1, step_limits)
        path = np.concatenate([head, tail[1:].numpy()]) if keep else head
        path_t = torch.as_tensor(path, dtype=trajs.dtype, device=trajs.device)[None]
        report = checked(robot, path_t, observation, task, validity, trees)[0]
        out.append(path_t[0])
        out_reports.append(report)
        if report.valid:
            notes.append(f"{label}: RRTConnect in {result.planning_s + result.simplify_s:.2f} s, valid")
            return True
        notes.append(f"{label}: RRTConnect's path fails the check: {report.reason()}")
        return False

    if any(connect(f"goal {b}", trajs[b]) for b in goals):
        return torch.stack(out), out_reports, notes
    if config.new_ends and not isinstance(task, PlaceTask) and time.perf_counter() < deadline - 0.05:
        ends = new_ends(robot, trajs[goals], task, checker, validity, polish_config, config, keep, seed)
        notes.append(f"{len(ends)} new free end configurations of the task's pose")
        for k, traj in enumerate(ends[:config.goals]):
            if connect(f"new end {k}", traj):
                break
    return (torch.stack(out) if out else None), out_reports, notes


def new_ends(robot: RobotModel, trajs: torch.Tensor, task, checker: ScanStateChecker, validity: ValidityConfig,
             polish_config: PolishConfig, config: FallbackConfig, keep: int, seed: int) -> torch.Tensor:
    """Trajectories (K, H, 10) like trajs (G, H, 10) whose ends are other solutions of the task's pose (a goal
    pose, or the grasp nearest each): ``new_ends`` jittered copies of every end moved onto the pose by damped
    least squares, kept when they meet the task's tolerances and pass the checker (a grasp's approach line
    rebuilt before the last), ranked by their distance to the end they started from. A goal pose is also
    backed off along its approach axis, up to 3/4 of the goal's position tolerance (the pose itself may touch
    the object it was rendered around)."""
    generator = torch.Generator().manual_seed(int(seed))
    ends = trajs[:, -1].double().cpu()
    copies = ends.repeat_interleave(config.new_ends, 0)
    scale = torch.tensor([0.25, 0.25, 0.5] + [0.5] * 7, dtype=torch.float64)  # the base anywhere within ~0.5 m
    jitter = torch.randn(copies.shape, generator=generator, dtype=torch.float64) * scale
    jitter[::config.new_ends] = 0.0  # the unjittered end first
    seeds = copies + jitter
    if isinstance(task, GoalTask):  # the goal pose, and backed off along its approach axis within the tolerance
        targets = torch.as_tensor(task.goal_pose, dtype=torch.float64)[None].repeat(len(seeds), 1, 1)
        back = torch.linspace(0.0, 0.75 * validity.goal_position_m, config.new_ends, dtype=torch.float64)
        targets[:, :3, 3] -= back.repeat(len(ends))[:, None] * targets[:, :3, 2]
    else:
        targets = nearest_grasp_pose(robot.tcp_pose(seeds), task.grasp_poses, 0.05)
    solved = reach_tcp_poses(robot, seeds, targets.contiguous(), config.new_end_iterations)
    errors = task_errors(robot.tcp_pose(solved).numpy(), task)
    if isinstance(task, GoalTask):
        ok = (errors["position_error_m"] <= validity.goal_position_m) & (errors["orientation_error_deg"] <= validity.goal_orientation_deg)
    else:
        ok = (errors["position_error_m"] <= validity.grasp_position_m) & (errors["orientation_error_deg"] <= validity.grasp_orientation_deg)
    ok = torch.as_tensor(ok) & (checker(solved) if not isinstance(task, GraspTask) else torch.ones(len(solved), dtype=bool))
    index = torch.nonzero(ok).flatten()
    if len(index) == 0:
        return trajs[:0]
    origin = torch.div(index, config.new_ends, rounding_mode="floor")
    out = smoothstep_blend(trajs[origin].double().cpu(), solved[index] - trajs[origin, -1].double().cpu())
    if isinstance(task, GraspTask) and keep:
        out = approach_line(robot, out, keep, polish_config.approach_distance, polish_config.approach_iterations)
    moved = (solved[index] - ends[origin]).abs().amax(-1)
    return out[torch.argsort(moved)].to(trajs.dtype)


def plan_b(robot: RobotModel, guidance: GuidanceConfig, polish_config: PolishConfig, config: FallbackConfig,
           trajs: torch.Tensor, reports: list[CandidateReport], costs: list[float], observation, task,
           validity: ValidityConfig, seed: int, trees: ObstacleTrees | None = None) -> PlanBOutcome:
    """Repair, then the RRT fallback, for candidates trajs (B, H, 10) none of which is valid; trees: the
    observation's ObstacleTrees for the exact check (None: built when needed)."""
    trees = trees or ObstacleTrees(observation, task)
    deadline = time.perf_counter() + config.budget_s
    order = sorted(range(len(reports)), key=lambda b: (_failure_rank(reports[b]), costs[b]))
    found, found_reports, notes = [], [], []
    if config.repair and config.repair_candidates:
        repaired, repaired_reports = repair(robot, guidance, polish_config, config, trajs, order, observation, task,
                                            validity, trees)
        found.append(repaired)
        found_reports += repaired_reports
        valid = sum(r.valid for r in repaired_reports)
        notes.append(f"repair: {valid} of {len(repaired_reports)} valid")
        if valid:
            return PlanBOutcome(torch.cat(found), found_reports, "repaired", notes)
    if config.rrt and available():
        pool, pool_reports = trajs, reports  # the repaired candidates are goals too, ranked with the rest
        if found:
            pool, pool_reports = torch.cat([found[0].to(trajs.dtype), trajs]), found_reports + reports
        pool_costs = [0.0] * (len(pool_reports) - len(reports)) + list(costs)
        pool_order = sorted(range(len(pool_reports)), key=lambda b: (_failure_rank(pool_reports[b]), pool_costs[b]))
        paths, path_reports, rrt_notes = rrt_fallback(robot, config, pool, pool_reports, pool_order, observation, task,
                                                      validity, polish_config, deadline, seed, trees)
        notes += [f"fallback: {n}" for n in rrt_notes]
        if paths is not None:
            found.append(paths)
            found_reports += path_reports
        if any(r.valid for r in path_reports):
            return PlanBOutcome(torch.cat(found), found_reports, "fallback", notes)
    elif config.rrt:
        notes.append("fallback: the OMPL bindings are not installed")
    return PlanBOutcome(torch.cat(found) if found else None, found_reports, "", notes)
