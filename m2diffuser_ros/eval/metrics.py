"""The benchmark's metrics: one function per metric, each citing its definition.

Per trajectory (``evaluate_trajectory``) and over a set of them (``aggregate``). Trajectories are
robot-centric (H, 10) numpy arrays in the joint order of kinematics.md, waypoints ``dt`` apart
(0.08 s, the MπNets convention of the paper's code). Sources of the definitions:

- [P] the M2Diffuser paper, Sec. III-A/B (success, time, collision rate, joint violation,
  smoothness) and Tables II-V; [C] its released evaluator (``eval/metrics.py``, copied from
  MπNets, Fishman et al. 2022); [B] Balasubramanian et al., "On the analysis of movement
  smoothness", J. NeuroEng. Rehabil. 12:112 (2015), and their reference ``sparc`` code;
  [I] issue 8 of this project (the geometric grasp / placement checks that stand in for the
  paper's Isaac Sim checks until the physics issue lands).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from ..robot.kinematics import GRIPPER_LINKS
from ..robot.model import RobotModel, gripper_boxes
from ..task_error import goal_errors, grasp_errors, place_errors, rotation_angle_deg
from ..tasks import GoalTask, GraspTask, PlaceTask
from .collision import CollisionModel
from .config import MetricsConfig, SparcConfig
from .outcome import PATHS, ground_truth_success, is_planner, plan_path, published, published_success


# ---------------------------------------------------------------------------------------- SPARC
def sparc(speed: np.ndarray, fs: float, config: SparcConfig | None = None) -> float:
    """Spectral arc length of a speed profile [B]; nearer 0 is smoother, more sub-movements lower it.

    speed (N,) >= 0 sampled at ``fs`` Hz. As the reference code: zero-pad to
    2^(ceil(log2 N) + padlevel) points, FFT, normalise the magnitude by its maximum, keep
    frequencies <= the cut-off, then the band from the first to the last frequency whose magnitude
    is >= the amplitude threshold, and return minus the arc length of that curve with frequency
    normalised by the band width. One change: the cut-off (10 Hz) is capped at the Nyquist frequency
    fs / 2. The reference takes the full two-sided FFT, so above Nyquist it walks into the mirrored
    negative frequencies; with dt = 0.08 s (fs = 12.5 Hz, Nyquist 6.25 Hz) the 10 Hz cut-off would
    do exactly that. Reference example: exp(-5 t²), t = np.arange(-1, 1, 0.01) at 100 Hz scores
    -1.41403 (the closed interval, 201 samples, gives -1.41399). Returns nan when nothing moves.
    """
    config = config or SparcConfig()
    speed = np.asarray(speed, dtype=np.float64).reshape(-1)
    if len(speed) < 2 or not np.isfinite(speed).all() or not np.abs(speed).max() > 0:
        return float("nan")
    nfft = int(2 ** (math.ceil(math.log2(len(speed))) + config.padlevel))
    freq = np.arange(nfft) * (fs / nfft)
    mag = np.abs(np.fft.fft(speed, nfft))
    mag = mag / mag.max()
    keep = freq <= min(config.cutoff_hz, fs / 2.0)
    freq, mag = freq[keep], mag[keep]
    above = np.flatnonzero(mag >= config.amplitude_threshold)
    freq, mag = freq[above[0]:above[-1] + 1], mag[above[0]:above[-1] + 1]
    if len(freq) < 2:
        return 0.0  # a single spectral line: a constant profile's DC component only
    return float(-np.sum(np.sqrt((np.diff(freq) / (freq[-1] - freq[0])) ** 2 + np.diff(mag) ** 2)))


def speed_profiles(q: np.ndarray, tcp_positions: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(configuration speed (H-1,), end-effector speed (H-1,)) [C]: ||Δq|| / dt over all 10 joints
    (m and rad mixed, as the paper's code does) and ||Δp_tcp|| / dt (m/s)."""
    return (np.linalg.norm(np.diff(q, axis=0), axis=-1) / dt,
            np.linalg.norm(np.diff(tcp_positions, axis=0), axis=-1) / dt)


def is_smooth(config_sparc: float, ee_sparc: float, threshold: float = -1.6) -> bool:
    """Smooth when both SPARC values are >= ``threshold`` (our definition; see below).

    The paper [P] writes "if all these values are below -1.6, we consider the trajectory to be
    smooth", and its code [C] counts ``sparc < -1.6`` as smooth. That contradicts SPARC itself [B]
    (and the paper's next sentence is also inverted): values nearer 0 are smoother; one bell-shaped
    reach scores about -1.4 and every extra sub-movement or tremor pushes it lower. We therefore
    count a trajectory as smooth when both values are at or above the threshold, and report the
    paper's literal rate beside ours (``smooth_paper``) so the two can be compared. A profile with
    no motion (nan) counts as smooth.
    """
    values = [v for v in (config_sparc, ee_sparc) if math.isfinite(v)]
    return all(v >= threshold for v in values)


# ---------------------------------------------------------------------------------- violations
BODY_PARTS = ("base", "arm", "gripper", "held_object")


def point_parts(robot: RobotModel, count: int) -> np.ndarray:
    """(count,) index into BODY_PARTS of each of ``robot.surface_points(q, count)``: the base is link
    base_link, the gripper the flange and finger links (kinematics.GRIPPER_LINKS), the arm every Gen3
    link from arm_base_link to the bracelet."""
    _, frames = robot.local_surface_points(count)
    names = [robot.frame_names[f] for f in frames]
    return np.array([0 if n == "base_link" else 2 if n in GRIPPER_LINKS else 1 for n in names], dtype=np.int64)


def part_depths(robot: RobotModel, q: torch.Tensor, model: CollisionModel, task, config: MetricsConfig) -> np.ndarray:
    """Penetration depth (H, 4) in m (0 where free) of each body part (BODY_PARTS order) with the scene [P, C].

    The robot is ``config.surface_points`` (1024) surface points per waypoint (the paper's dense
    robot points); a part's depth = max(0, -min signed distance of its points). The target object
    is an obstacle at every waypoint except the last of a grasp (the grasp check judges that
    contact; the paper's code skips the last waypoint of grasps and placements altogether, we keep
    the rest of the scene there). For a placement the held object (``config.held_points`` of its
    points) must not penetrate the scene either, except at the last waypoint, where it rests on its
    support (the placement check's height band judges that); it is 0 for the other tasks.
    """
    H = q.shape[0]
    out = torch.zeros(H, len(BODY_PARTS), dtype=torch.float64)
    with torch.no_grad():
        poses = robot.link_poses(q)
        surf = robot.surface_points(q, config.surface_points, poses=poses)  # (H, N, 3)
        d = model.robot_distance(robot, surf)
        if isinstance(task, GraspTask):
            d[-1] = model.robot_distance(robot, surf[-1], include_target=False)
        parts = torch.as_tensor(point_parts(robot, surf.shape[-2]), device=d.device)
        for k in range(3):
            if bool((parts == k).any()):
                out[:, k] = (-d[:, parts == k].min(dim=-1).values).clamp(min=0.0).double().cpu()
        if isinstance(task, PlaceTask) and H > 1:
            tcp = robot.tcp_pose(q[:-1], poses[:-1])
            held = _held_points(task, config.held_points, q.dtype)
            pts = held @ tcp[:, :3, :3].transpose(-1, -2) + tcp[:, None, :3, 3]  # (H-1, M, 3)
            out[:-1, 3] = (-model.distance(pts).min(dim=-1).values).clamp(min=0.0).double().cpu()
    return out.numpy()


def collision_depths(robot: RobotModel, q: torch.Tensor, model: CollisionModel, task, config: MetricsConfig) -> np.ndarray:
    """Penetration depth (H,) in m (0 where free) of the robot (and a held object) with the scene at
    each waypoint [P, C]: the deepest of ``part_depths``."""
    return part_depths(robot, q, model, task, config).max(axis=-1)


def _held_points(task: PlaceTask, count: int, dtype) -> torch.Tensor:
    """(M, 3) held-object points in the TCP frame (object_points are in the object frame)."""
    return torch.as_tensor(task.points_in_tcp(count), dtype=dtype)


def self_collision_depth(robot: RobotModel, q: torch.Tensor) -> np.ndarray:
    """Overlap (H,) in m of the robot's non-adjacent link spheres (0 where free) [P, C]."""
    with torch.no_grad():
        return (-robot.self_collision_distance(q)).clamp(min=0.0).double().cpu().numpy()


def joint_limit_excess(robot: RobotModel, q: np.ndarray) -> float:
    """Largest excursion (m or rad) of any joint beyond its position limits, 0 if within [P, C]."""
    return float(waypoint_limit_excess(robot, q).max())


def waypoint_limit_excess(robot: RobotModel, q: np.ndarray) -> np.ndarray:
    """(H,) largest excursion (m or rad) of any joint beyond its position limits at each waypoint."""
    lim = robot.joint_limits(torch.float64).numpy()
    return np.maximum(np.maximum(lim[:, 0] - q, q - lim[:, 1]), 0.0).max(axis=-1)


def step_limit_ratio(robot: RobotModel, q: np.ndarray) -> float:
    """Largest |q[h+1] - q[h]| / step limit over joints and steps (> 1: a velocity violation).
    Reported beside the paper's metrics; not part of success (the paper checks positions only)."""
    return float((np.abs(np.diff(q, axis=0)) / robot.step_limits(torch.float64).numpy()).max())


# ------------------------------------------------------------------------------------- paths
def ee_path(tcp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative end-effector path (H,) in m and degrees from the start [C] (the paper's Fig. 11):
    position steps ||Δp|| and orientation steps angle(R_h^T R_{h+1}), summed."""
    pos = np.linalg.norm(np.diff(tcp[:, :3, 3], axis=0), axis=-1)
    ang = rotation_angle_deg(tcp[:-1, :3, :3], tcp[1:, :3, :3])
    return np.concatenate([[0.0], np.cumsum(pos)]), np.concatenate([[0.0], np.cumsum(ang)])


def resample_path(cumulative: np.ndarray, samples: int) -> list[float]:
    """The cumulative path at ``samples`` evenly spaced normalised planning steps in [0, 1]."""
    s = np.linspace(0.0, 1.0, len(cumulative))
    return np.interp(np.linspace(0.0, 1.0, samples), s, cumulative).round(5).tolist()


# ------------------------------------------------------------------------------- task checks
def _in_boxes(points_tcp: np.ndarray, centres: np.ndarray, halves: np.ndarray, shrink: float = 0.0) -> np.ndarray:
    """(K, N) whether points (N, 3) lie inside boxes shrunk by ``shrink``."""
    return (np.abs(points_tcp[None] - centres[:, None]) <= (halves[:, None] - shrink)).all(-1)


def grasp_check(robot: RobotModel, tcp: np.ndarray, object_points: np.ndarray, config: MetricsConfig,
                target: CollisionModel | None = None) -> dict[str, float]:
    """Geometric grasp success at the final TCP pose (4, 4) [I], standing in for the paper's
    close-lift-and-hold test in Isaac Sim (2 cm / 15° of slip) until the physics issue replaces it.

    The gripper is around the object when at least ``grasp_min_points_between`` object points
    (base frame, (N, 3)) lie in the closing region between the open fingers; the fingers and palm
    are free of it when no object point lies inside them deeper than ``grasp_finger_tolerance``
    and, if the target's SDF is known, no gripper surface point is deeper than that in the object.
    Also returns the minimum gripper-object distance (m; the paper's Fig. 9a): the signed distance
    of the gripper's surface points in the object's SDF when known, else the distance of the object
    points to the gripper boxes (0 when inside).
    """
    centres, halves, region = gripper_boxes(robot)
    local = (np.asarray(object_points, np.float64) - tcp[:3, 3]) @ tcp[:3, :3]
    between = int(_in_boxes(local, region[:1], region[1:])[0].sum())
    inside = int(_in_boxes(local, centres, halves, config.grasp_finger_tolerance).any(0).sum())
    out_d = np.maximum(np.abs(local[None] - centres[:, None]) - halves[:, None], 0.0)
    min_distance = float(np.linalg.norm(out_d, axis=-1).min())
    free = inside == 0
    if target is not None and target.target is not None:
        T = torch.as_tensor(tcp, dtype=torch.float64)
        pts = robot.gripper_points_at_pose(T, config.grasp_gripper_points)
        with torch.no_grad():
            d = float(target.target(pts).min())
        free = free and d >= -config.grasp_finger_tolerance
        min_distance = d  # signed: negative when the gripper penetrates the object
    ok = between >= config.grasp_min_points_between and free
    return {"grasp_ok": bool(ok), "object_points_between": between, "object_points_in_gripper": inside,
            "fingers_free": bool(free), "gripper_object_distance_m": min_distance}


def place_check(tcp: np.ndarray, task: PlaceTask, config: MetricsConfig) -> dict[str, float]:
    """Geometric placement success at the final TCP pose [P, I]: the horizontal overlap ratio of
    the object's box footprint with the target area >= ``place_min_overlap`` (0.5, the paper's
    ε_OR), and the object resting on its support: its base within ``place_height_band_m`` of the
    support surface and its up axis within ``place_max_tilt_deg`` of vertical (it would topple or
    fall otherwise; the physics issue will replace this by 600 settled simulation steps).
    Also returns the horizontal centre distance to the target area (m; the paper's Fig. 9b)."""
    e = {k: float(v[0]) for k, v in place_errors(tcp[None], task).items()}
    lo, hi = config.place_height_band_m
    ok = (e["overlap_ratio"] >= config.place_min_overlap and lo <= e["height_above_target_m"] <= hi
          and e["tilt_deg"] <= config.place_max_tilt_deg)
    return {"place_ok": bool(ok), "overlap_ratio": e["overlap_ratio"], "height_above_target_m": e["height_above_target_m"],
            "tilt_deg": e["tilt_deg"], "center_distance_m": e["position_error_m"]}


def final_errors(robot: RobotModel, tcp: np.ndarray, task, config: MetricsConfig, object_points: np.ndarray | None,
                 model: CollisionModel | None) -> dict[str, float]:
    """Task success of the final TCP pose and the final errors (the paper's Fig. 9).

    final_position_error_m / final_orientation_error_deg: to the goal pose (goal reaching, success
    within 4 cm and 20° [P]); to the nearest candidate grasp (grasping, finger-swapped candidates
    count as the same grasp); the object's horizontal centre distance to the target area and its
    tilt (placement).
    """
    if isinstance(task, GoalTask):
        e = {k: float(v[0]) for k, v in goal_errors(tcp[None], task).items()}
        ok = e["position_error_m"] <= config.goal_position_m and e["orientation_error_deg"] <= config.goal_orientation_deg
        return {"task_ok": bool(ok), "final_position_error_m": e["position_error_m"],
                "final_orientation_error_deg": e["orientation_error_deg"]}
    if isinstance(task, GraspTask):
        e = grasp_errors(tcp[None], task)
        g = grasp_check(robot, tcp, task.object_points if object_points is None else object_points, config, model)
        return {"task_ok": g["grasp_ok"], "final_position_error_m": float(e["position_error_m"][0]),
                "final_orientation_error_deg": float(e["orientation_error_deg"][0]), **g}
    if isinstance(task, PlaceTask):
        p = place_check(tcp, task, config)
        return {"task_ok": p["place_ok"], "final_position_error_m": p["center_distance_m"],
                "final_orientation_error_deg": p["tilt_deg"], **p}
    raise ValueError(f"unknown task type {type(task).__name__}")


# ------------------------------------------------------------------------------ per trajectory
def evaluate_trajectory(robot: RobotModel, trajectory: np.ndarray, task, model: CollisionModel, config: MetricsConfig,
                        object_points: np.ndarray | None = None, expert: np.ndarray | None = None) -> dict:
    """All per-trajectory metrics of one (H, 10) trajectory as a JSON-able dict.

    success [P]: the task check passes and the trajectory is physically valid: no scene collision
    (deeper than ``collision_tolerance``), no self-collision, no joint beyond its limits.
    ``expert``: the expert trajectory of the same task, for the end-effector path comparison.
    Where it fails: collision_waypoint / self_collision_waypoint, the first waypoint of a scene /
    self-collision (-1: none); collision_part, the body part (BODY_PARTS) deepest in the scene at
    the first scene-colliding waypoint ("" when free); first_violation_waypoint, the first waypoint
    with a scene or self-collision or a joint beyond its limits (-1: none).
    """
    q = np.asarray(trajectory, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 10 or len(q) < 2 or not np.isfinite(q).all():
        raise ValueError(f"trajectory must be a finite (H >= 2, 10) array, got shape {q.shape}")
    qt = torch.as_tensor(q)
    with torch.no_grad():
        tcp = robot.tcp_pose(qt).numpy()
    parts = part_depths(robot, qt, model, task, config)
    depth = parts.max(axis=-1)
    self_depth = self_collision_depth(robot, qt)
    scene_hit = depth > config.collision_tolerance
    self_hit = self_depth > config.self_collision_tolerance
    limit_hit = waypoint_limit_excess(robot, q) > config.limit_tolerance
    limit = joint_limit_excess(robot, q)
    cs, es = speed_profiles(q, tcp[:, :3, 3], config.dt)
    config_sparc = sparc(cs, 1.0 / config.dt, config.sparc)
    ee_sparc = sparc(es, 1.0 / config.dt, config.sparc)
    task_part = final_errors(robot, tcp[-1], task, config, object_points, model)
    path_m, path_deg = ee_path(tcp)
    physical = not scene_hit.any() and not self_hit.any() and limit <= config.limit_tolerance
    out = {
        "success": bool(task_part["task_ok"] and physical),
        "physically_valid": bool(physical),
        "scene_collision": bool(scene_hit.any()),
        "collision_depth_m": float(depth.max()),
        "collision_waypoint": _first(scene_hit),
        "collision_part": BODY_PARTS[int(np.argmax(parts[_first(scene_hit)]))] if scene_hit.any() else "",
        "self_collision": bool(self_hit.any()),
        "self_collision_waypoint": _first(self_hit),
        "first_violation_waypoint": _first(scene_hit | self_hit | limit_hit),
        "self_collision_depth_m": float(self_depth.max()),
        "joint_limit_violation": bool(limit > config.limit_tolerance),
        "joint_limit_excess": limit,
        "step_limit_ratio": step_limit_ratio(robot, q),
        "config_sparc": config_sparc,
        "ee_sparc": ee_sparc,
        "smooth": is_smooth(config_sparc, ee_sparc, config.smooth_threshold),
        "smooth_paper": bool(all(v < config.smooth_threshold for v in (config_sparc, ee_sparc) if math.isfinite(v))),
        "ee_path_m": float(path_m[-1]),
        "ee_path_deg": float(path_deg[-1]),
        "ee_path_m_curve": resample_path(path_m, config.path_samples),
        "ee_path_deg_curve": resample_path(path_deg, config.path_samples),
        **task_part,
    }
    if expert is not None:
        with torch.no_grad():
            e_m, e_deg = ee_path(robot.tcp_pose(torch.as_tensor(np.asarray(expert, np.float64))).numpy())
        out["expert_ee_path_m"], out["expert_ee_path_deg"] = float(e_m[-1]), float(e_deg[-1])
    return out


def _first(flags: np.ndarray) -> int:
    """Index of the first True of (H,) flags, -1 when none."""
    return int(np.argmax(flags)) if flags.any() else -1


# ---------------------------------------------------------------------------------- aggregates
def _rate(flags) -> float:
    flags = [bool(f) for f in flags]
    return 100.0 * sum(flags) / len(flags) if flags else float("nan")


def _mean_std(values) -> tuple[float, float]:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    return (float(v.mean()), float(v.std())) if len(v) else (float("nan"), float("nan"))


def _median(values) -> float:
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], np.float64)
    return float(np.median(v)) if len(v) else float("nan")


def _percentiles(times: list) -> dict[str, float]:
    """time_all_p50/p95/p99_s: percentiles of every plan's solve time (the latency a caller sees)."""
    v = np.array([t for t in times if t is not None], dtype=float)
    return {f"time_all_p{q}_s": float(np.percentile(v, q)) if len(v) else float("nan") for q in (50, 95, 99)}


def _path_shares(records: list[dict]) -> dict[str, float]:
    """path_<p>_pct: the share (%) of the planner's published plans made by each path (outcome.PATHS)."""
    paths = [plan_path(r) for r in records if published(r) and is_planner(r)]
    return {f"path_{p}_pct": _rate(x == p for x in paths) for p in PATHS}


def aggregate(records: list[dict]) -> dict[str, float]:
    """Table figures over records of one method (dicts with ``metrics`` and ``solve_time_s``).

    n: tasks; planned: tasks where the method returned a trajectory (OMPL may not).
    published_success_pct (the headline): tasks whose plan was published (outcome.published: the
    planner's validity check passed) and succeeds against the ground truth, over all tasks;
    published_pct: tasks with a published plan. success_pct [P, Table II]: tasks whose trajectory
    succeeds against the ground truth, published or not, over all tasks. path_sampled/repaired/
    fallback_pct: the share of the published plans each planner path made (nan for the
    methods that are not the planner). time_* [P]: wall time of the
    successful plans only, mean ± std (and median). Over the returned trajectories [P, Table III]:
    collision_pct, scene or self-collision; scene/self_collision_pct separately; depth_*_cm, the
    average and median of each colliding case's deepest scene penetration (one value per colliding
    trajectory; the paper's code pools every contact of every waypoint instead); config/ee_sparc,
    averages; smooth_pct (ours: both SPARC >= threshold) and smooth_paper_pct (both below it);
    joint_violation_pct; step_violation_pct (a velocity check beyond the paper). Path lengths
    [C, Fig. 11] over the successful plans, mean ± std, and the median ratio to the expert's on
    the same tasks. time_all_mean_s: mean time of every plan (the cost of a method that never succeeds);
    time_all_p50/p95/p99_s: percentiles of every plan's time (the latency to promise).
    """
    n = len(records)
    planned = [r["metrics"] for r in records if r.get("metrics")]
    ok = [r for r in records if r.get("metrics") and r["metrics"]["success"]]
    times = [r.get("solve_time_s") for r in ok]
    t_mean, t_std = _mean_std(times)
    colliding = [m["collision_depth_m"] * 100.0 for m in planned if m["scene_collision"]]
    pm, pm_std = _mean_std(r["metrics"]["ee_path_m"] for r in ok)
    pd, pd_std = _mean_std(r["metrics"]["ee_path_deg"] for r in ok)
    ratio_m = [r["metrics"]["ee_path_m"] / r["metrics"]["expert_ee_path_m"] for r in ok
               if r["metrics"].get("expert_ee_path_m", 0) > 1e-9]
    ratio_deg = [r["metrics"]["ee_path_deg"] / r["metrics"]["expert_ee_path_deg"] for r in ok
                 if r["metrics"].get("expert_ee_path_deg", 0) > 1e-9]
    return {
        "n": n, "planned": len(planned), "errors": sum(1 for r in records if r.get("error")),
        "published_success_pct": _rate(published_success(r) for r in records),
        "published_pct": _rate(published(r) for r in records),
        "success_pct": _rate(ground_truth_success(r) for r in records),
        **_path_shares(records),
        "time_mean_s": t_mean, "time_std_s": t_std, "time_median_s": _median(times),
        "time_all_mean_s": _mean_std(r.get("solve_time_s") for r in records)[0],
        **_percentiles([r.get("solve_time_s") for r in records]),
        "collision_pct": _rate(m["scene_collision"] or m["self_collision"] for m in planned),
        "scene_collision_pct": _rate(m["scene_collision"] for m in planned),
        "self_collision_pct": _rate(m["self_collision"] for m in planned),
        "depth_mean_cm": _mean_std(colliding)[0], "depth_median_cm": _median(colliding),
        "config_sparc": _mean_std(m["config_sparc"] for m in planned)[0],
        "ee_sparc": _mean_std(m["ee_sparc"] for m in planned)[0],
        "smooth_pct": _rate(m["smooth"] for m in planned),
        "smooth_paper_pct": _rate(m["smooth_paper"] for m in planned),
        "joint_violation_pct": _rate(m["joint_limit_violation"] for m in planned),
        "step_violation_pct": _rate(m["step_limit_ratio"] > 1.0 + 1e-9 for m in planned),
        "task_ok_pct": _rate(m["task_ok"] for m in planned),
        "ee_path_m_mean": pm, "ee_path_m_std": pm_std, "ee_path_deg_mean": pd, "ee_path_deg_std": pd_std,
        "path_ratio_m_median": _median(ratio_m), "path_ratio_deg_median": _median(ratio_deg),
        "position_error_median_m": _median(m["final_position_error_m"] for m in planned),
        "orientation_error_median_deg": _median(m["final_orientation_error_deg"] for m in planned),
    }
