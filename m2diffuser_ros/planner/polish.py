"""Trajectory polish after the last denoising step — our addition to the paper's Alg. 2.

The guided sampler leaves the final waypoint centimetres and degrees off the task and can exceed
the per-waypoint step limits. Cheap stages close that gap, batched over the candidates:

1. **End waypoint**: Adam on q_{H-1} alone (FK of B configurations) against the task's pose target
   (goal: position² + w·rotation² to the goal pose; grasp / place: the guidance energy of the task,
   i.e. the nearest candidate grasp or the placement chamfer, plus an upright term for placement)
   plus the joint limits and the scene collision of that waypoint. The change Δ is blended into the
   trajectory with a smoothstep s²(3 - 2s) over the horizon (zero at q0, zero velocity at both ends).
2. **Whole trajectory**: a few Adam iterations on the guidance costs (collision, smoothness,
   limits, self-collision) plus the end-waypoint objective of stage 1, waypoint 0 fixed.
3. **Snap** (grasping): damped least squares puts q_{H-1} exactly on the nearest candidate grasp
   (the costs above trade a centimetre of it for clearance, and the fingers then close beside the
   object), blended in like stage 1. Not for goal reaching: an exact goal pose near its support
   collides more often than the tolerance gains.
4. **Approach line** (grasping): the TCP of the last ``approach_waypoints`` waypoints before the
   end is put on the straight line from the final TCP pose back along its approach axis,
   ``approach_distance`` at the first of them, orientation held — the expert's approach — so the
   open fingers slide onto the object instead of sweeping it away.
5. **Re-parametrisation**: each path up to the approach (or descent) line is resampled uniformly in
   the step-limit norm max_j |Δq_j| / limit_j; the line's waypoints keep their even spacing. The path
   itself does not change, and since that norm obeys the triangle inequality, every resampled step
   respects the limits whenever that part's length is ≤ its number of steps.

The validity check (planner.validity) judges the result; nothing here assumes a stage succeeded.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from pytorch_kinematics.transforms import matrix_to_axis_angle

from ..costs import chomp_hinge, chomp_hinge_derivative, pose_distance_sq, with_finger_swaps
from ..guidance.config import GuidanceConfig
from ..guidance.objective import weighted_total
from ..guidance.state import TrajectoryKinematics
from ..guidance.terms import held_object_distance, scene_distance_with_gradient
from ..robot import RobotModel
from ..robot.model import TCP_FRAME
from ..tasks import GoalTask, GraspTask, PlaceTask


@dataclass(frozen=True)
class PolishConfig:
    """enabled: run the polish (false: the sampler's output as is, the paper's method alone).
    end_iterations: Adam steps on the last waypoint. end_learning_rate (rad or m): step size of the first
    of those. end_final_learning_rate (rad or m): step size of the last (constant for 3/4 of them, then geometric decay).
    end_surface_points: robot points of the last waypoint for its collision cost (one waypoint: dense is cheap).
    rotation_weight: w of the goal pose error |Δp|² + w·||R - R*||²_F / 4 (per unit of 1 - cos θ).
    upright_weight: placement: weight of 1 - cos(tilt) of the held object's up axis, added to the energy.
    trajectory_iterations: Adam steps on the costs + end objective over the whole trajectory (0 skips them).
    trajectory_learning_rate (rad or m): step size of those. trajectory_surface_points: robot points per waypoint
    for their collision cost (0: the guidance's ``surface_points``; denser finds the near misses the validity
    check's 1024 points see).
    snap_iterations: grasping: damped least-squares steps taking the last waypoint exactly onto the nearest
    of the task's candidate grasps (whichever grasp energy guided) after the trajectory steps (0: none),
    blended in like the end stage.
    approach_waypoints: grasping: waypoints before the last put on the final pose's approach line (0: off).
    approach_distance (m): how far back along it the first of them lies. approach_iterations: damped
    least-squares steps for that (also the descent's). descent_waypoints: placement: waypoints before the
    last put on the vertical line above the final TCP pose, ``descent_distance`` (m) above at the first of
    them, so the held object comes down onto its support (0: off). descent_last_gap (m): how far above the
    final pose the waypoint before the last lies (the held object clears its support by more than the scan
    SDF's error until the last waypoint). descent_short_distance (m): the descent from this lower height
    instead, for the candidates whose held object does not clear the scene by the collision's ``held_margin``
    on the full descent and does on this one (a shelf's compartment has no room above the object; 0: off).
    reparametrize: resample each path up to the approach / descent line uniformly in the step-limit norm."""

    enabled: bool = True
    end_iterations: int = 100
    end_learning_rate: float = 0.08
    end_final_learning_rate: float = 0.002
    end_surface_points: int = 512
    rotation_weight: float = 0.05
    upright_weight: float = 0.2
    trajectory_iterations: int = 10
    trajectory_learning_rate: float = 0.005
    trajectory_surface_points: int = 0
    snap_iterations: int = 4
    approach_waypoints: int = 6
    approach_distance: float = 0.1
    approach_iterations: int = 4
    descent_waypoints: int = 6
    descent_distance: float = 0.1
    descent_last_gap: float = 0.04
    descent_short_distance: float = 0.06
    reparametrize: bool = True

    def __post_init__(self):
        counts = (self.end_iterations, self.trajectory_iterations, self.snap_iterations,
                  self.approach_waypoints, self.approach_iterations, self.trajectory_surface_points,
                  self.descent_waypoints)
        if min(counts) < 0 or self.end_surface_points < 1 or self.approach_distance <= 0 \
                or self.descent_distance <= 0 or not 0 < self.descent_last_gap <= self.descent_distance \
                or not (self.descent_short_distance == 0
                        or self.descent_last_gap <= self.descent_short_distance <= self.descent_distance):
            raise ValueError(f"polish iterations and approach waypoints must be >= 0, end_surface_points >= 1 and "
                             f"approach_distance and descent_distance > 0, 0 < descent_last_gap <= descent_distance, "
                             f"descent_short_distance 0 or between descent_last_gap and descent_distance, "
                             f"got {self}")
        if min(self.end_learning_rate, self.end_final_learning_rate) <= 0 or self.trajectory_learning_rate <= 0 \
                or min(self.rotation_weight, self.upright_weight) < 0:
            raise ValueError(f"polish learning rates must be > 0 and the rotation and upright weights >= 0, got {self}")


def goal_pose_error(tcp: torch.Tensor, goal_pose, rotation_weight: float) -> torch.Tensor:
    """(B,) |p - p*|² + w·||R - R*||²_F / 4 of TCP poses (B, 4, 4) to a goal pose (4, 4)."""
    goal = torch.as_tensor(goal_pose, dtype=tcp.dtype, device=tcp.device)
    return pose_distance_sq(tcp, goal[None], rotation_weight)[0][:, 0]


def placement_tilt_cost(tcp: torch.Tensor, task: PlaceTask) -> torch.Tensor:
    """(B,) 1 - cos(tilt) of the held object's up axis, posed by TCP poses (B, 4, 4) and the in-hand transform."""
    tcp_from_object = torch.tensor(task.tcp_from_object, dtype=tcp.dtype, device=tcp.device)
    return 1.0 - (tcp @ tcp_from_object)[:, 2, 2]


def smoothstep_blend(q: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
    """q (B, H, D) + s²(3 - 2s)·delta (B, D), s = h / (H - 1): waypoint 0 unchanged, the last moved by delta."""
    s = torch.linspace(0.0, 1.0, q.shape[1], dtype=q.dtype, device=q.device)
    return q + (s * s * (3.0 - 2.0 * s))[None, :, None] * delta[:, None]


def step_lengths(q: torch.Tensor, step_limits: torch.Tensor) -> torch.Tensor:
    """(B, H-1) step lengths of paths q (B, H, D) in the step-limit norm max_j |Δq_j| / step_limits_j."""
    return ((q[:, 1:] - q[:, :-1]).abs() / step_limits).amax(-1)


def reparametrize_uniform(q: torch.Tensor, step_limits: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Resample paths q (B, H, D) at H points equally spaced in the norm max_j |Δq_j| / step_limits_j.

    Returns (resampled (B, H, D) with the same first and last waypoints, path length (B,) in steps).
    Every resampled step is ≤ length / (H - 1) in that norm (chords are no longer than arcs).
    """
    batch, horizon, dof = q.shape
    steps = step_lengths(q, step_limits)  # (B, H-1)
    arc = torch.cat([q.new_zeros(batch, 1), steps.cumsum(-1)], -1)  # (B, H)
    length = arc[:, -1]
    target = torch.linspace(0.0, 1.0, horizon, dtype=q.dtype, device=q.device)[None] * length[:, None]
    upper = torch.searchsorted(arc.contiguous(), target.contiguous(), right=True).clamp(1, horizon - 1)
    lo_s, hi_s = arc.gather(1, upper - 1), arc.gather(1, upper)
    w = ((target - lo_s) / (hi_s - lo_s).clamp_min(1e-12)).clamp(0.0, 1.0)
    index = lambda i: i[..., None].expand(-1, -1, dof)  # noqa: E731
    lo_q, hi_q = q.gather(1, index(upper - 1)), q.gather(1, index(upper))
    out = lo_q + w[..., None] * (hi_q - lo_q)
    out[:, 0], out[:, -1] = q[:, 0], q[:, -1]
    return out, length


def reparametrize_head(q: torch.Tensor, step_limits: torch.Tensor, fixed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``reparametrize_uniform`` on waypoints 0 .. H-1-fixed of q (B, H, D); the last ``fixed`` + 1 stay.

    The approach / descent line spaces its waypoints evenly along the final few centimetres; resampling
    them with the rest of the path would crowd them onto the final pose (the held object or the open
    fingers then touch what they approach one waypoint early). Returns (q, path length (B,) in steps)."""
    if fixed <= 0:
        return reparametrize_uniform(q, step_limits)
    head, head_length = reparametrize_uniform(q[:, :q.shape[1] - fixed], step_limits)
    tail_length = step_lengths(q[:, q.shape[1] - fixed - 1:], step_limits).sum(-1)
    return torch.cat([head, q[:, q.shape[1] - fixed:]], 1), head_length + tail_length


def reach_tcp_poses(robot: RobotModel, q: torch.Tensor, target: torch.Tensor, iterations: int,
                    damping: float = 0.05) -> torch.Tensor:
    """Configurations q (N, 10) moved toward TCP poses target (N, 4, 4): damped least squares on the
    whole-body TCP Jacobian from each configuration (the smallest joint change), clamped to the limits.
    The rotation error is the log map of target · currentᵀ, as in the expert's ``refine``."""
    limits = robot.joint_limits(q.dtype, q.device)
    eye = torch.eye(6, dtype=q.dtype, device=q.device)
    for _ in range(iterations):
        jacobian, tcp = robot.tcp_jacobian(q)  # (N, 6, 10), (N, 4, 4)
        rotation = matrix_to_axis_angle(target[:, :3, :3] @ tcp[:, :3, :3].transpose(-1, -2))  # world frame, as J's rows
        error = torch.cat([target[:, :3, 3] - tcp[:, :3, 3], rotation], -1)
        jjt = jacobian @ jacobian.transpose(-1, -2) + damping**2 * eye
        q = q + (jacobian.transpose(-1, -2) @ torch.linalg.solve(jjt, error[..., None]))[..., 0]
        q = torch.maximum(torch.minimum(q, limits[:, 1]), limits[:, 0])
    return q


def approach_line(robot: RobotModel, q: torch.Tensor, waypoints: int, distance: float, iterations: int,
                  vertical: bool = False, nearest: float | None = None) -> torch.Tensor:
    """q (B, H, 10) with the TCP of waypoints H-1-j, j = 1..waypoints, moved onto the line from the final
    TCP pose back along its approach axis (-z), or straight up (``vertical``: the base frame's +z, a
    placement's descent), the final orientation held (``reach_tcp_poses``): evenly from ``distance`` back
    (j = waypoints) to ``nearest`` back (j = 1; None: distance / waypoints, i.e. j·distance/waypoints).
    Waypoints 0 and H-1 never move."""
    batch, horizon, dof = q.shape
    waypoints = min(waypoints, horizon - 2)
    if waypoints <= 0:
        return q
    final = robot.tcp_pose(q[:, -1])  # (B, 4, 4)
    nearest = distance / waypoints if nearest is None or waypoints == 1 else nearest
    j = torch.arange(waypoints, 0, -1, dtype=q.dtype, device=q.device)  # j = W..1
    back = nearest + (distance - nearest) * (j - 1) / max(waypoints - 1, 1)
    target = final[:, None].repeat(1, waypoints, 1, 1)  # (B, W, 4, 4)
    if vertical:
        target[..., 2, 3] += back[None, :]
    else:
        target[..., :3, 3] -= back[None, :, None] * final[:, None, :3, 2]
    moved = reach_tcp_poses(robot, q[:, horizon - 1 - waypoints:horizon - 1].reshape(-1, dof),
                            target.reshape(-1, 4, 4), iterations)
    out = q.clone()
    out[:, horizon - 1 - waypoints:horizon - 1] = moved.reshape(batch, waypoints, dof)
    return out


def descent(robot: RobotModel, guidance: GuidanceConfig, config: PolishConfig, q: torch.Tensor, observation,
            task: PlaceTask) -> torch.Tensor:
    """q (B, H, 10) with the placement's descent line (``approach_line``, vertical) from descent_distance, or
    per candidate from descent_short_distance where only that one keeps the held object ``held_margin`` clear
    of the scene on the line's waypoints (the last, where it rests, excepted)."""
    full = approach_line(robot, q, config.descent_waypoints, config.descent_distance, config.approach_iterations,
                         vertical=True, nearest=config.descent_last_gap)
    collision = guidance.collision
    if not config.descent_short_distance or config.descent_short_distance == config.descent_distance \
            or not collision.held_points:
        return full
    short = approach_line(robot, q, config.descent_waypoints, config.descent_short_distance, config.approach_iterations,
                          vertical=True, nearest=config.descent_last_gap)
    line = slice(q.shape[1] - 1 - min(config.descent_waypoints, q.shape[1] - 2), q.shape[1] - 1)

    def clearance(path: torch.Tensor) -> torch.Tensor:  # (B,) the held object's clearance along the line
        with torch.no_grad():
            tcp = robot.tcp_pose(path[:, line])
            return held_object_distance(observation.sdf, tcp, task, collision.held_points,
                                        collision.floor_height).flatten(1).min(-1).values

    use_short = (clearance(full) < collision.held_margin) & (clearance(short) >= collision.held_margin)
    return torch.where(use_short[:, None, None], short, full)


def nearest_grasp_pose(tcp: torch.Tensor, grasp_poses, rotation_weight: float) -> torch.Tensor:
    """(B, 4, 4): per TCP pose (B, 4, 4) the nearest of the candidate grasps (K, 4, 4) in position² +
    w·rotation², each also taken finger-swapped (the grasp energy's distance)."""
    grasps = with_finger_swaps(torch.as_tensor(grasp_poses, dtype=tcp.dtype, device=tcp.device))
    return grasps[pose_distance_sq(tcp, grasps, rotation_weight)[0].argmin(-1)]


def _end_schedule(config: PolishConfig, i: int) -> float:
    """Learning-rate factor of end iteration i: 1 for the first 3/4, then geometric decay to the final rate."""
    start = int(0.75 * config.end_iterations)
    if i < start:
        return 1.0
    decay = config.end_final_learning_rate / config.end_learning_rate
    return decay ** ((i - start) / max(1, config.end_iterations - 1 - start))


def _end_terms(guidance: GuidanceConfig, task, with_collision: bool = True) -> tuple:
    """The guidance terms of the end objective: joint limits, the base footprint, the scene collision, and the task energy
    (goal reaching uses the exact pose error of ``_end_pose_terms`` instead)."""
    energy = () if isinstance(task, GoalTask) else (guidance.energies()[int(task.type)],)
    return (guidance.joint_limits, guidance.footprint) + ((guidance.collision,) if with_collision else ()) + energy


def _end_pose_terms(guidance: GuidanceConfig, config: PolishConfig, tcp: torch.Tensor, task) -> torch.Tensor:
    """(B,) the end objective's terms of the TCP poses (B, 4, 4) beyond the guidance terms: the goal pose
    error, or the held object's tilt for placement."""
    energy = guidance.energies()[int(task.type)]
    if isinstance(task, GoalTask):
        return energy.weight * goal_pose_error(tcp, task.goal_pose, config.rotation_weight)
    if isinstance(task, PlaceTask) and config.upright_weight > 0:
        return energy.weight * config.upright_weight * placement_tilt_cost(tcp, task)
    return tcp.new_zeros(tcp.shape[0])


def _end_objective(robot: RobotModel, guidance: GuidanceConfig, config: PolishConfig, last: torch.Tensor,
                   observation, task, poses: torch.Tensor | None = None) -> torch.Tensor:
    """Weighted task error + joint-limit + collision cost (B,) of last waypoints (B, D), differentiable
    with autograd; poses: their frame poses (B, F, 4, 4) when already computed."""
    kin = TrajectoryKinematics.compute(robot, last[:, None], config.end_surface_points,
                                       poses=None if poses is None else poses[:, None])
    total, _ = weighted_total(_end_terms(guidance, task), kin, observation, task)
    return total + _end_pose_terms(guidance, config, kin.final_tcp, task)


def _end_objective_and_gradient(robot: RobotModel, guidance: GuidanceConfig, config: PolishConfig,
                                last: torch.Tensor, observation, task) -> tuple[torch.Tensor, torch.Tensor]:
    """``_end_objective`` (B,) of last waypoints (B, D) and its gradient (B, D), the chain rule through
    the kinematics by hand: FK, the posed surface points and the scene SDF's gradient without autograd
    (the collision term is most of the work), autograd only for the terms of q and of the TCP pose.
    About 15 % less time than ``_end_objective``'s forward and backward (2.7 vs 3.1 ms at 8 x 512 points)."""
    collision = guidance.collision
    poses, pullback = robot.link_poses_with_pullback(last)  # (B, F, 4, 4)
    pose_grad = torch.zeros_like(poses)
    value = last.new_zeros(last.shape[0])
    field, margin = collision.last_waypoint_field(observation, task)
    checked = collision.weight != 0 and field is not None
    if checked:
        points = robot.surface_points(last, config.end_surface_points, poses=poses)  # (B, N, 3), no graph
        d, d_grad = scene_distance_with_gradient(field, points, robot, collision.floor_height)
        value = collision.weight * chomp_hinge(d, margin).sum(-1)
        point_grad = (collision.weight * chomp_hinge_derivative(d, margin))[..., None] * d_grad
        pose_grad = robot.surface_points_pullback(point_grad)
    q = last.detach()[:, None].requires_grad_(True)
    tcp = robot.tcp_pose(last, poses=poses).detach().requires_grad_(True)
    with torch.enable_grad():
        kin = TrajectoryKinematics.compute(robot, q, config.end_surface_points, final_tcp=tcp)
        rest, _ = weighted_total(_end_terms(guidance, task, with_collision=False), kin, observation, task)
        rest = rest + _end_pose_terms(guidance, config, tcp, task)
        target = collision.target_cost(robot, tcp, task) if checked and int(task.type) in collision.skip_last_for else None
        if target is not None:
            rest = rest + collision.weight * target
        q_grad, tcp_grad = torch.autograd.grad(rest.sum(), [q, tcp], allow_unused=True)
    if tcp_grad is not None:
        pose_grad[:, robot.frame_index(TCP_FRAME)] += tcp_grad
    gradient = pullback(pose_grad)
    if q_grad is not None:
        gradient = gradient + q_grad[:, 0]
    return value + rest.detach(), gradient


def polish(robot: RobotModel, guidance: GuidanceConfig, config: PolishConfig, q: torch.Tensor, observation,
           task) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """Polish trajectories q (B, H, 10) in joint units; waypoint 0 never moves.

    Returns (polished (B, H, 10), diagnostics: path_length_steps (B,) in the step-limit norm).
    """
    q = q.detach().clone()
    if config.end_iterations:
        last = q[:, -1].clone().requires_grad_(True)
        optimizer = torch.optim.Adam([last], lr=config.end_learning_rate)
        schedule = torch.optim.lr_scheduler.LambdaLR(optimizer, lambda i: _end_schedule(config, i))
        for _ in range(config.end_iterations):
            last.grad = _end_objective_and_gradient(robot, guidance, config, last.detach(), observation, task)[1]
            optimizer.step()
            schedule.step()
        q = smoothstep_blend(q, last.detach() - q[:, -1])
    if config.trajectory_iterations:
        moving = q[:, 1:].clone().requires_grad_(True)
        optimizer = torch.optim.Adam([moving], lr=config.trajectory_learning_rate)
        for _ in range(config.trajectory_iterations):
            optimizer.zero_grad()
            kin = TrajectoryKinematics.compute(robot, torch.cat([q[:, :1], moving], 1),
                                               config.trajectory_surface_points or guidance.surface_points)
            costs, _ = weighted_total(guidance.costs(), kin, observation, task)
            end = _end_objective(robot, guidance, config, moving[:, -1], observation, task, poses=kin.poses[:, -1])
            (costs + end).sum().backward()
            optimizer.step()
        q = torch.cat([q[:, :1], moving.detach()], 1)
    on_line = 0  # waypoints before the last that the approach / descent line placed
    if isinstance(task, GraspTask):
        if config.snap_iterations:
            target = nearest_grasp_pose(robot.tcp_pose(q[:, -1]), task.grasp_poses, guidance.grasp.rotation_weight)
            q = smoothstep_blend(q, reach_tcp_poses(robot, q[:, -1], target, config.snap_iterations) - q[:, -1])
        q = approach_line(robot, q, config.approach_waypoints, config.approach_distance, config.approach_iterations)
        on_line = config.approach_waypoints
    elif isinstance(task, PlaceTask) and config.descent_waypoints:
        q = descent(robot, guidance, config, q, observation, task)
        on_line = config.descent_waypoints
    step_limits = robot.step_limits(q.dtype, q.device)
    if config.reparametrize:
        q, length = reparametrize_head(q, step_limits, min(on_line, q.shape[1] - 2))
    else:
        length = step_lengths(q, step_limits).sum(-1)
    limits = robot.joint_limits(q.dtype, q.device)
    q = torch.maximum(torch.minimum(q, limits[:, 1]), limits[:, 0])  # a box projection: steps only shrink
    return q, {"path_length_steps": length}
