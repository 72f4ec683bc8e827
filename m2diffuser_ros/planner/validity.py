"""Validity of candidate trajectories: scene collision at dense points, self-collision, limits, task error.

Every failed check becomes a Violation naming the constraint, the first waypoint at fault and by how
much, so a planner user (or the ROS node's response) can say precisely why a plan was refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..guidance.terms import footprint_distance, gripper_box_distance, held_object_distance, scene_distance
from ..robot import JOINT_NAMES, RobotModel
from ..scene.labels import LABEL_OBJECT
from ..task_error import task_errors
from ..tasks import GoalTask, GraspTask, PlaceTask


@dataclass(frozen=True)
class ValidityConfig:
    """Thresholds. collision_tolerance: penetration depth (m) tolerated at the dense surface points
    (scan SDFs are accurate to about one voxel; negative: a clearance required instead); surface_points: dense robot points per waypoint;
    floor_height: the floor plane (base frame) that points off the base body must stay above.
    Goal: 4 cm / 20° (the paper). Grasp: distance to the nearest candidate grasp, and no point of the
    target (task.object_points, scanned) deeper than grasp_finger_depth_m in the open gripper's
    finger and palm boxes (the fingers must close around the object). Place: overlap ratio
    of the object's footprint with the target area, a band for the object's height above it and
    place_max_tilt_deg: the largest tilt of the object's up axis (it would topple beyond it).
    held_points / held_collision_tolerance: placement: the held object's points (``PlaceTask.points_in_tcp``)
    against the scene and the floor at every waypoint but the last (where it rests on its support), with
    their own tolerance (negative: a clearance; it must be smaller than the robot's, the object is lowered
    close to the support). footprint_clearance (m): the base footprint's clearance required on the floor map
    (scene/floor.py), when the observation has one: the legs and low boards that the SDF's voxels cannot
    resolve (None: not checked). footprint_spacing (m): between the footprint's points. exact_clearance (m): the plan to be
    published is checked once more against the scan's obstacle points themselves (``exact_violation``): no
    robot point, nor (placement) held-object point, nearer than this to any of them, where the SDF's 4 cm
    voxels read up to 2 cm long (None: not checked). approach_contact_waypoints: grasping: the waypoints before
    the last that approach the target (the polish's approach line) are checked like the last one, against the
    scene without the target, and the target's points may reach at most grasp_finger_depth_m into the open
    gripper's finger and palm boxes there (the open fingers slide around the object; 0: the last alone)."""

    surface_points: int = 1024
    collision_tolerance: float = -0.01
    held_points: int = 256
    held_collision_tolerance: float = -0.005
    floor_height: float | None = 0.0
    self_collision_tolerance: float = 0.0
    limit_tolerance: float = 1e-6
    step_limit_factor: float = 1.0
    goal_position_m: float = 0.04
    goal_orientation_deg: float = 20.0
    grasp_position_m: float = 0.03
    grasp_orientation_deg: float = 20.0
    grasp_finger_depth_m: float = 0.005
    place_min_overlap: float = 0.5
    place_height_band_m: tuple[float, float] = (-0.02, 0.05)
    place_max_tilt_deg: float = 15.0
    footprint_clearance: float | None = 0.01
    footprint_spacing: float = 0.02
    exact_clearance: float | None = 0.005
    approach_contact_waypoints: int = 6

    def __post_init__(self):
        if self.approach_contact_waypoints < 0:
            raise ValueError(f"approach_contact_waypoints must be >= 0, got {self.approach_contact_waypoints}")
        if self.surface_points < 1 or self.held_points < 1 or not abs(self.collision_tolerance) < 1e3 \
                or not abs(self.held_collision_tolerance) < 1e3 or self.step_limit_factor <= 0:
            raise ValueError(f"invalid ValidityConfig {self}")


# Thresholds that accept every candidate (demos and tests of the publishing path with untrained networks).
OPEN_THRESHOLDS = {"collision_tolerance": 100.0, "held_collision_tolerance": 100.0, "self_collision_tolerance": 100.0,
                   "limit_tolerance": 100.0, "footprint_clearance": -100.0, "exact_clearance": -100.0, "step_limit_factor": 100.0, "grasp_position_m": 100.0, "grasp_orientation_deg": 360.0,
                   "goal_position_m": 100.0, "goal_orientation_deg": 360.0, "grasp_finger_depth_m": 100.0,
                   "place_min_overlap": 0.0,
                   "place_height_band_m": (-100.0, 100.0), "place_max_tilt_deg": 180.0}


def open_validity_parameters(prefix: str = "planner.validity.") -> dict:
    """OPEN_THRESHOLDS as ROS parameter overrides (dotted names, lists for arrays)."""
    return {prefix + k: list(v) if isinstance(v, tuple) else v for k, v in OPEN_THRESHOLDS.items()}


@dataclass(frozen=True)
class Violation:
    """One failed check: constraint name, first waypoint at fault (-1: the task), amount, description."""

    constraint: str
    waypoint: int
    amount: float
    message: str


@dataclass
class CandidateReport:
    """Validity of one candidate with its task errors (floats) and violations."""

    index: int
    violations: list[Violation]
    task_error: dict[str, float]

    @property
    def valid(self) -> bool:
        return not self.violations

    def reason(self) -> str:
        return "valid" if self.valid else "; ".join(v.message for v in self.violations)


def _first(mask: np.ndarray) -> int:
    idx = np.flatnonzero(mask)
    return int(idx[0]) if len(idx) else -1


def check_candidates(robot: RobotModel, q: torch.Tensor, observation, task, config: ValidityConfig) -> list[CandidateReport]:
    """Check trajectories q (B, H, 10) in joint units; one report per candidate."""
    with torch.no_grad():
        poses = robot.link_poses(q)
        pts = robot.surface_points(q, config.surface_points, poses=poses)
        depth = scene_distance(observation.sdf, pts, robot, config.floor_height).min(-1).values  # (B, H)
        contact = getattr(observation, "contact_field", lambda: None)() if isinstance(task, GraspTask) else None
        near = min(config.approach_contact_waypoints, q.shape[1] - 1) + 1  # a grasp's waypoints at its target
        if contact is not None:  # they may come near the target (the last touches it), not the rest of the scene
            depth[:, -near:] = scene_distance(contact, pts[:, -near:], robot, config.floor_height).min(-1).values
        depth = depth.cpu().numpy()
        self_d = robot.self_collision_distance(q, poses=poses).cpu().numpy()
        footprint = base_clearance(robot, observation, q, config)  # (B, H) or None
        tcp_t = robot.tcp_pose(q[:, -1])
        tcp = tcp_t.double().cpu().numpy()
        held = None
        if isinstance(task, PlaceTask) and q.shape[1] > 1:  # (B, H-1) the held object's clearance
            tcp_all = robot.tcp_pose(q[:, :-1], poses=poses[:, :-1])
            held = held_object_distance(observation.sdf, tcp_all, task, config.held_points, config.floor_height)
            held = held.min(-1).values.cpu().numpy()
        finger_depth = approach_depth = None
        if isinstance(task, GraspTask):  # deepest target point inside the gripper boxes (m): (B,) at the end, (B, near-1)
            tcp_near = robot.tcp_pose(q[:, -near:], poses=poses[:, -near:]).reshape(-1, 4, 4)
            inside = (-gripper_box_distance(robot, tcp_near, task.object_points)).amax((-1, -2)).reshape(q.shape[0], near)
            finger_depth, approach_depth = inside[:, -1].cpu().numpy(), inside[:, :-1].cpu().numpy()
        lim = robot.joint_limits(torch.float64).numpy()
        steps = robot.step_limits(torch.float64).numpy() * config.step_limit_factor
    qn = q.detach().double().cpu().numpy()
    contact_last = isinstance(task, GraspTask) and contact is None  # no contact field: skip the last waypoint
    errors = task_errors(tcp, task)
    reports = []
    for b in range(q.shape[0]):
        v: list[Violation] = []
        d = depth[b, :-1] if contact_last else depth[b]
        bad = d < -config.collision_tolerance
        if bad.any():
            h = _first(bad)
            if d.min() < 0:
                message = f"scene collision {-d.min() * 100:.1f} cm deep (first at waypoint {h})"
            else:  # a required clearance (negative tolerance) not kept
                message = (f"scene collision: clearance {d.min() * 100:.1f} cm < the {-config.collision_tolerance * 100:g} cm "
                           f"required (first at waypoint {h})")
            v.append(Violation("collision", h, float(-d.min()), message))
        if approach_depth is not None and contact is not None and (approach_depth[b] > config.grasp_finger_depth_m).any():
            k = _first(approach_depth[b] > config.grasp_finger_depth_m)
            h = q.shape[1] - near + k
            v.append(Violation("approach_fingers", h, float(approach_depth[b].max()),
                               f"target points {approach_depth[b].max() * 100:.1f} cm inside the open gripper on its approach "
                               f"(first at waypoint {h})"))
        if footprint is not None and (footprint[b] < config.footprint_clearance).any():
            h, worst = _first(footprint[b] < config.footprint_clearance), float(footprint[b].min())
            what = f"{-worst * 100:.1f} cm deep" if worst < 0 else f"clearance {worst * 100:.1f} cm < {config.footprint_clearance * 100:g} cm"
            v.append(Violation("footprint", h, config.footprint_clearance - worst,
                               f"base footprint on the floor map: {what} (first at waypoint {h})"))
        if held is not None and (held[b] < -config.held_collision_tolerance).any():
            h, worst = _first(held[b] < -config.held_collision_tolerance), float(held[b].min())
            what = f"{-worst * 100:.1f} cm deep" if worst < 0 else f"clearance {worst * 100:.1f} cm < {-config.held_collision_tolerance * 100:g} cm"
            v.append(Violation("held_collision", h, -worst, f"held object in the scene: {what} (first at waypoint {h})"))
        bad = self_d[b] < -config.self_collision_tolerance
        if bad.any():
            h = _first(bad)
            v.append(Violation("self_collision", h, float(-self_d[b].min()), f"self-collision {-self_d[b].min() * 100:.1f} cm (waypoint {h})"))
        over = np.maximum(lim[:, 0] - qn[b], qn[b] - lim[:, 1])  # (H, 10)
        if (over > config.limit_tolerance).any():
            h, j = np.unravel_index(np.argmax(over), over.shape)
            v.append(Violation("joint_limits", int(h), float(over.max()), f"{JOINT_NAMES[j]} beyond its limit by {over.max():.3f} at waypoint {h}"))
        step_over = np.abs(np.diff(qn[b], axis=0)) - steps
        if (step_over > 1e-9).any():
            h, j = np.unravel_index(np.argmax(step_over), step_over.shape)
            v.append(Violation("step_limits", int(h) + 1, float(step_over.max()), f"{JOINT_NAMES[j]} step exceeds its limit by {step_over.max():.3f} at waypoint {h + 1}"))
        err = {k: float(val[b]) for k, val in errors.items() if k != "candidate"}
        if finger_depth is not None:
            err["finger_depth_m"] = float(finger_depth[b])
        v.extend(_task_violations(err, task, config))
        reports.append(CandidateReport(b, v, err))
    return reports


class ObstacleTrees:
    """KD-trees (scipy) of an observation's obstacle scan points, built on first use: ``every`` and ``rest``
    (a grasp's obstacles without its target; the same tree otherwise); either is None without points."""

    def __init__(self, observation, task):
        self.observation, self.task = observation, task
        self._trees = None

    def trees(self):
        if self._trees is None:
            from scipy.spatial import cKDTree

            points = np.asarray(self.observation.points, np.float64)
            labels = np.asarray(self.observation.labels)
            obstacle = np.isin(labels, self.observation.obstacle_labels)
            every = cKDTree(points[obstacle]) if obstacle.any() else None
            rest = every
            if isinstance(self.task, GraspTask):
                keep = obstacle & (labels != LABEL_OBJECT)
                rest = cKDTree(points[keep]) if keep.any() else None
            self._trees = (every, rest)
        return self._trees


def exact_violation(robot: RobotModel, q: torch.Tensor, observation, task, config: ValidityConfig,
                    trees: ObstacleTrees | None = None) -> Violation | None:
    """The check of a plan q (H, 10) against the scan's obstacle points (``exact_clearance``): robot surface
    points (and a placement's held object but where it rests) keep that distance from every point; a grasp's
    last waypoints (``approach_contact_waypoints`` and the last) are checked without the target. trees: the observation's ObstacleTrees, built once per plan
    (None: built here). None when it passes or does not apply."""
    if config.exact_clearance is None or getattr(observation, "points", None) is None \
            or getattr(observation, "labels", None) is None:
        return None
    every, last_tree = (trees or ObstacleTrees(observation, task)).trees()
    with torch.no_grad():
        poses = robot.link_poses(q)
        points = robot.surface_points(q, config.surface_points, poses=poses).double().cpu().numpy()  # (H, N, 3)
        held = None
        if isinstance(task, PlaceTask) and q.shape[0] > 1:
            tcp = robot.tcp_pose(q[:-1], poses=poses[:-1])
            local = torch.as_tensor(task.points_in_tcp(config.held_points), dtype=tcp.dtype)
            held = (local @ tcp[..., :3, :3].transpose(-1, -2) + tcp[..., None, :3, 3]).double().cpu().numpy()
    bound = config.exact_clearance  # only nearer points matter: the search stops at this distance (inf beyond)

    def nearest(tree, pts: np.ndarray) -> np.ndarray:  # (..., N, 3) -> (...) nearest scan point within bound
        return tree.query(pts.reshape(-1, 3), distance_upper_bound=bound)[0].reshape(pts.shape[:-1]).min(-1)

    near = min(config.approach_contact_waypoints, q.shape[0] - 1) + 1 if isinstance(task, GraspTask) else 1
    gaps = np.full(q.shape[0], np.inf)
    if every is not None and q.shape[0] > near:
        gaps[:-near] = nearest(every, points[:-near])
    if last_tree is not None:
        gaps[-near:] = nearest(last_tree, points[-near:])
    what = "robot"
    if held is not None and every is not None:
        held_gaps = nearest(every, held)
        if held_gaps.min() < gaps[:-1].min():
            what = "held object"
        gaps[:-1] = np.minimum(gaps[:-1], held_gaps)
    bad = gaps < config.exact_clearance
    if not bad.any():
        return None
    h = _first(bad)
    return Violation("exact_collision", h, float(config.exact_clearance - gaps.min()),
                     f"scan points {gaps.min() * 100:.1f} cm from the {what} (at least {config.exact_clearance * 100:g} cm; "
                     f"first at waypoint {h})")


def base_clearance(robot: RobotModel, observation, q: torch.Tensor, config: ValidityConfig) -> np.ndarray | None:
    """(..., H) the base footprint's clearance (m) on the observation's floor map for q (..., H, 10); None when
    the observation has no floor map or the check is off."""
    floor = getattr(observation, "floor", None)
    if floor is None or config.footprint_clearance is None:
        return None
    with torch.no_grad():
        return footprint_distance(floor, robot, q, config.footprint_spacing).min(-1).values.cpu().numpy()


def _task_violations(err: dict[str, float], task, cfg: ValidityConfig) -> list[Violation]:
    out = []
    if isinstance(task, GoalTask | GraspTask):
        pos_lim, ang_lim = ((cfg.goal_position_m, cfg.goal_orientation_deg) if isinstance(task, GoalTask)
                            else (cfg.grasp_position_m, cfg.grasp_orientation_deg))
        label = "goal" if isinstance(task, GoalTask) else "grasp"
        if err["position_error_m"] > pos_lim:
            out.append(Violation(f"{label}_position", -1, err["position_error_m"],
                                 f"{label} position error {err['position_error_m'] * 100:.1f} cm > {pos_lim * 100:.0f} cm"))
        if err["orientation_error_deg"] > ang_lim:
            out.append(Violation(f"{label}_orientation", -1, err["orientation_error_deg"],
                                 f"{label} orientation error {err['orientation_error_deg']:.1f}° > {ang_lim:.0f}°"))
        if err.get("finger_depth_m", -1.0) > cfg.grasp_finger_depth_m:
            out.append(Violation("grasp_fingers", -1, err["finger_depth_m"],
                                 f"target points {err['finger_depth_m'] * 100:.1f} cm inside the open gripper's fingers or palm "
                                 f"(at most {cfg.grasp_finger_depth_m * 100:.1f} cm)"))
    elif isinstance(task, PlaceTask):
        if err["overlap_ratio"] < cfg.place_min_overlap:
            out.append(Violation("place_overlap", -1, err["overlap_ratio"],
                                 f"placement overlap {err['overlap_ratio']:.2f} < {cfg.place_min_overlap:.2f}"))
        lo, hi = cfg.place_height_band_m
        h = err["height_above_target_m"]
        if not lo <= h <= hi:
            out.append(Violation("place_height", -1, h, f"object base {h * 100:.1f} cm from the target surface (allowed {lo * 100:.0f}..{hi * 100:.0f} cm)"))
        if err["tilt_deg"] > cfg.place_max_tilt_deg:
            out.append(Violation("place_tilt", -1, err["tilt_deg"],
                                 f"placed object tilted {err['tilt_deg']:.1f}° > {cfg.place_max_tilt_deg:.0f}°"))
    return out
