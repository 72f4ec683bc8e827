"""Costs and energies of the guided sampler (paper Eq. 10-17), all sharing one signature.

``term(kin, observation, task) -> TermValue`` with ``kin`` the TrajectoryKinematics of the batch,
``observation`` the SceneObservation (its ``sdf`` answers signed distances in the base frame), and
``task`` a GoalTask / GraspTask / PlaceTask. ``TermValue.value`` is (B,) — one value per trajectory,
differentiable with respect to ``kin.q`` — and ``diagnostics`` holds detached per-term figures.
Every term also carries its guidance ``weight`` λ and ``active_below``, the schedule of the
denoising steps at which it acts (the guided sampler reads both; the terms ignore them).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..costs import chomp_hinge, pose_distance_sq, with_finger_swaps
from ..tasks import GoalTask, GraspTask, PlaceTask, TaskType
from .state import TrajectoryKinematics


@dataclass
class TermValue:
    """One term's value per trajectory and its detached diagnostics."""

    value: torch.Tensor  # (B,)
    diagnostics: dict[str, torch.Tensor] = field(default_factory=dict)


@dataclass(frozen=True)
class WeightedTerm:
    """What every term carries for the guided sampler: its weight λ and its schedule — it acts at
    denoising indices i < active_below (i = T-1 … 0) and in the refinement iterations."""

    weight: float = 1.0
    active_below: int = 1_000_000


def _floor_distance(points: torch.Tensor, robot, floor_height: float) -> torch.Tensor:
    """(..., N) height of robot surface points (..., N, 3) above the floor; +inf for the base body's points."""
    on_base = torch.as_tensor(robot.surface_points_on_base(points.shape[-2]), device=points.device)
    return torch.where(on_base, torch.full_like(points[..., 2], float("inf")), points[..., 2] - floor_height)


def scene_distance(sdf, points: torch.Tensor, robot, floor_height: float | None) -> torch.Tensor:
    """Signed distance (..., N) of robot surface points (..., N, 3) to the scene SDF and, for points
    off the base body, to the floor plane z = floor_height (the crop removes the floor from scans)."""
    d = sdf.query(points)
    if floor_height is None:
        return d
    return torch.minimum(d, _floor_distance(points, robot, floor_height))


def scene_distance_with_gradient(sdf, points: torch.Tensor, robot, floor_height: float | None
                                 ) -> tuple[torch.Tensor, torch.Tensor]:
    """``scene_distance`` (..., N) and its gradient (..., N, 3) in the points, without autograd."""
    d, gradient = sdf.query_with_gradient(points)
    if floor_height is None:
        return d, gradient
    floor = _floor_distance(points, robot, floor_height)
    below = floor < d
    up = gradient.new_tensor([0.0, 0.0, 1.0])
    return torch.where(below, floor, d), torch.where(below[..., None], up, gradient)


def gripper_box_distance(robot, tcp: torch.Tensor, points) -> torch.Tensor:
    """Signed box distance (B, K, N) of points (N, 3) to the open gripper's K finger / palm boxes at
    TCP poses (B, 4, 4): negative inside (minus the depth to the nearest face), positive outside
    (the largest per-axis gap, a lower bound of the Euclidean distance)."""
    pts = torch.as_tensor(points, dtype=tcp.dtype, device=tcp.device)
    local = (pts[None] - tcp[:, None, :3, 3]) @ tcp[:, :3, :3]  # (B, N, 3) in the TCP frame
    centres, halves = robot.gripper_box_tensors(tcp)
    gap = (local[:, None] - centres[None, :, None]).abs() - halves[None, :, None]  # (B, K, N, 3)
    return gap.max(-1).values  # max, not amax: the same values, and its backward is a scatter, not a mask (4x cheaper)


def chamfer_squared(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Symmetric chamfer of Eq. 16-17 with squared distances, averaged per side: (B,N,3),(B|1,M,3) -> (B,).

    The nearest neighbours are found without autograd; only the matched pairs' differences are
    differentiated. Value and gradient equal those of the min over the full (B, N, M) distance
    matrix (away from ties), without that matrix's backward: ~3x cheaper at 90 x 256 points.
    ``min(dim).indices``, not ``argmin``: on the CPU argmin is 2-3x slower.
    """
    b = b.expand(a.shape[0], -1, -1)
    with torch.no_grad():
        d = torch.cdist(a, b)
        nearest_in_b, nearest_in_a = d.min(2).indices, d.min(1).indices  # (B, N), (B, M)
    matched_b = b.gather(1, nearest_in_b[..., None].expand(-1, -1, 3))
    matched_a = a.gather(1, nearest_in_a[..., None].expand(-1, -1, 3))
    return (a - matched_b).square().sum(-1).mean(-1) + (b - matched_a).square().sum(-1).mean(-1)


@dataclass(frozen=True)
class CollisionCost(WeightedTerm):
    """Eq. 10-11 on the scene SDF at the robot surface points, summed over points and waypoints.

    margin: ε_c (m). skip_last_for: task types whose last waypoint may touch the target (grasping):
    that waypoint is checked against the observation's contact field (the scene without the target
    object, ``SceneObservation.contact_field()``), or skipped when the observation has none; and
    the target's points (``task.object_points``) must stay ``target_margin`` outside the open
    gripper's finger and palm boxes there (the fingers close around the object, not through it;
    None: not checked). contact_margin: ε_c of that last waypoint against the contact field (the
    support is near a grasp; None: margin).
    floor_height: the crop removes the floor from the scan, so the floor plane z = floor_height of
    the base frame is added as an obstacle for every point off the base body (None: no floor).
    held_points: placement: this many points of the held object (``PlaceTask.points_in_tcp``), carried by
    the TCP, keep ``held_margin`` from the scene and the floor at every waypoint but the last, where the
    object rests on its support (0: not checked).
    """

    margin: float = 0.03
    skip_last_for: tuple[int, ...] = (int(TaskType.GRASP),)
    floor_height: float | None = 0.0
    target_margin: float | None = 0.005
    contact_margin: float | None = None
    held_points: int = 64
    held_margin: float = 0.015
    name: str = "collision"

    def __post_init__(self):
        for name in ("margin", "target_margin", "contact_margin", "held_margin"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"CollisionCost.{name} must be > 0 (None: see the docstring), got {value}")
        if self.held_points < 0:
            raise ValueError(f"CollisionCost.held_points must be >= 0, got {self.held_points}")

    def __call__(self, kin: TrajectoryKinematics, observation, task) -> TermValue:
        pts = kin.surface
        contact = None
        if int(task.type) in self.skip_last_for:
            contact, margin = self.last_waypoint_field(observation, task)
            pts, last = pts[:, :-1], pts[:, -1:]
        if pts.shape[1] == 0 and contact is None:  # a single waypoint that is allowed contact
            zero = kin.q.new_zeros(kin.q.shape[0])
            return TermValue(zero, {"min_distance_m": torch.full_like(zero, float("inf"))})
        d = scene_distance(observation.sdf, pts, kin.robot, self.floor_height)  # (B, H', N)
        if contact is not None:
            d_last = scene_distance(contact, last, kin.robot, self.floor_height)  # (B, 1, N)
            cost = chomp_hinge(d, self.margin).sum((-1, -2)) + chomp_hinge(d_last, margin).sum((-1, -2))
            target = self.target_cost(kin.robot, kin.final_tcp, task)
            if target is not None:
                cost = cost + target
            d = torch.cat([d, d_last], 1)
            return TermValue(cost, {"min_distance_m": d.detach().flatten(1).min(-1).values})
        cost = chomp_hinge(d, self.margin).sum((-1, -2))
        diagnostics = {"min_distance_m": d.detach().flatten(1).min(-1).values}
        if isinstance(task, PlaceTask) and self.held_points and kin.q.shape[1] > 1:
            d_held = held_object_distance(observation.sdf, kin.tcp[:, :-1], task, self.held_points, self.floor_height)
            cost = cost + chomp_hinge(d_held, self.held_margin).sum((-1, -2))
            diagnostics["held_min_distance_m"] = d_held.detach().flatten(1).min(-1).values
        return TermValue(cost, diagnostics)


    def last_waypoint_field(self, observation, task) -> tuple[object | None, float]:
        """(field, margin) checking the last waypoint: for ``skip_last_for`` task types the contact field
        (None when the observation has none: that waypoint is not checked) and contact_margin, else the
        scene SDF and margin."""
        if int(task.type) not in self.skip_last_for:
            return observation.sdf, self.margin
        contact = getattr(observation, "contact_field", lambda: None)()
        return contact, self.margin if self.contact_margin is None else self.contact_margin

    def target_cost(self, robot, tcp: torch.Tensor, task) -> torch.Tensor | None:
        """(B,) hinge of the target's points inside the open gripper's boxes at the last waypoint's TCP
        poses (B, 4, 4), for a grasp checked against the contact field; None when it does not apply."""
        if not isinstance(task, GraspTask) or self.target_margin is None:
            return None
        inside = gripper_box_distance(robot, tcp, task.object_points)  # (B, K, N)
        return chomp_hinge(inside, self.target_margin).sum((-1, -2))


@dataclass(frozen=True)
class FootprintCost(WeightedTerm):
    """The base body against the floor map (scene/floor.py): the CHOMP hinge of the map's signed distance
    at points filling the base's footprint (``RobotModel.footprint_points``, ``spacing`` m apart), summed
    over points and waypoints. It sees the table legs and low boards that the scene SDF's voxels and the
    sparse surface points miss. Zero when the observation has no floor map. margin (m): the hinge's margin.
    spacing (m): between the footprint's points."""

    margin: float = 0.04
    spacing: float = 0.04
    name: str = "footprint"

    def __post_init__(self):
        if not (self.margin > 0 and self.spacing > 0):
            raise ValueError(f"FootprintCost.margin and spacing must be > 0, got {self.margin}, {self.spacing}")

    def __call__(self, kin: TrajectoryKinematics, observation, task) -> TermValue:
        floor = getattr(observation, "floor", None)
        if floor is None:
            zero = kin.q.new_zeros(kin.q.shape[0])
            return TermValue(zero, {"footprint_min_distance_m": torch.full_like(zero, float("inf"))})
        d = footprint_distance(floor, kin.robot, kin.q, self.spacing)  # (B, H, M)
        return TermValue(chomp_hinge(d, self.margin).sum((-1, -2)),
                         {"footprint_min_distance_m": d.detach().flatten(1).min(-1).values})


def footprint_distance(floor, robot, q: torch.Tensor, spacing: float) -> torch.Tensor:
    """Signed distance (..., M) of the floor map at the base footprint's points for configurations q (..., 10)."""
    return floor.query(robot.footprint_on_floor(q, spacing))


def held_object_distance(sdf, tcp: torch.Tensor, task: PlaceTask, count: int, floor_height: float | None) -> torch.Tensor:
    """Signed distance (..., M) of the held object's points, carried by TCP poses (..., 4, 4), to the
    scene SDF and the floor plane z = floor_height (None: no floor)."""
    local = torch.as_tensor(task.points_in_tcp(count), dtype=tcp.dtype, device=tcp.device)  # (M, 3)
    points = local @ tcp[..., :3, :3].transpose(-1, -2) + tcp[..., None, :3, 3]
    d = sdf.query(points)
    return d if floor_height is None else torch.minimum(d, points[..., 2] - floor_height)


@dataclass(frozen=True)
class SmoothnessCost(WeightedTerm):
    """Eq. 12: squared second differences along the horizon, base and arm DoFs weighted separately."""

    base_weight: float = 1.0
    arm_weight: float = 1.0
    name: str = "smoothness"

    def __call__(self, kin: TrajectoryKinematics, observation, task) -> TermValue:
        acc = kin.q[:, 2:] - 2.0 * kin.q[:, 1:-1] + kin.q[:, :-2]  # (B, H-2, 10)
        sq = acc.square()
        cost = self.base_weight * sq[..., :3].sum((-1, -2)) + self.arm_weight * sq[..., 3:].sum((-1, -2))
        return TermValue(cost, {"max_acceleration": acc.detach().abs().flatten(1).max(-1).values})


@dataclass(frozen=True)
class JointLimitCost(WeightedTerm):
    """Eq. 13-14: squared violation of the limits shrunk by the margin ε_l, summed over waypoints."""

    margin: float = 0.02
    name: str = "joint_limits"

    def __call__(self, kin: TrajectoryKinematics, observation, task) -> TermValue:
        lim = kin.robot.joint_limits(kin.q.dtype, kin.q.device)
        lower, upper = lim[:, 0] + self.margin, lim[:, 1] - self.margin
        violation = torch.relu(lower - kin.q) + torch.relu(kin.q - upper)
        return TermValue(violation.square().sum((-1, -2)), {"max_violation": violation.detach().flatten(1).max(-1).values})


@dataclass(frozen=True)
class StepLimitCost(WeightedTerm):
    """Squared excess of |q[h+1] - q[h]| over the per-waypoint step limits (velocity limits)."""

    scale: float = 1.0
    name: str = "step_limits"

    def __call__(self, kin: TrajectoryKinematics, observation, task) -> TermValue:
        limit = kin.robot.step_limits(kin.q.dtype, kin.q.device) * self.scale
        excess = torch.relu((kin.q[:, 1:] - kin.q[:, :-1]).abs() - limit)
        return TermValue(excess.square().sum((-1, -2)), {"max_excess": excess.detach().flatten(1).max(-1).values})


@dataclass(frozen=True)
class SelfCollisionCost(WeightedTerm):
    """Squared hinge on sphere-pair distances below ``margin`` (non-adjacent links), summed."""

    margin: float = 0.01
    name: str = "self_collision"

    def __call__(self, kin: TrajectoryKinematics, observation, task) -> TermValue:
        cost, nearest = kin.robot.self_collision_hinge(kin.q, self.margin, poses=kin.poses)  # (B, H) each
        return TermValue(cost.sum(-1), {"min_distance_m": nearest.amin(-1)})


@dataclass(frozen=True)
class GoalEnergy(WeightedTerm):
    """Eq. 17 between the gripper points at q_{H-1} and the gripper rendered at the goal pose.

    mode "chamfer" is the paper's symmetric chamfer. "paired" (the default) uses that both clouds
    are the same gripper points posed twice: the mean squared distance between corresponding
    points, zero exactly at the goal pose and more sensitive to orientation (the chamfer of a small,
    nearly symmetric gripper weighs a 90° roll about 3x less). points: gripper points per cloud.
    """

    points: int = 128
    mode: str = "paired"
    name: str = "goal"

    def __post_init__(self):
        if self.mode not in ("paired", "chamfer"):
            raise ValueError(f"GoalEnergy.mode must be 'paired' or 'chamfer', got {self.mode!r}")

    def __call__(self, kin: TrajectoryKinematics, observation, task: GoalTask) -> TermValue:
        local = kin.cached("gripper_local", lambda: torch.as_tensor(
            kin.robot.gripper_points_local(self.points), dtype=kin.q.dtype, device=kin.q.device))
        goal = torch.as_tensor(task.goal_pose, dtype=kin.q.dtype, device=kin.q.device)
        tcp = kin.final_tcp
        ours = local @ tcp[:, :3, :3].transpose(-1, -2) + tcp[:, None, :3, 3]
        target = (local @ goal[:3, :3].T + goal[:3, 3])[None]
        if self.mode == "paired":
            energy = (ours - target).square().sum(-1).mean(-1)
        else:
            energy = chamfer_squared(ours, target)
        err = (tcp[:, :3, 3] - goal[:3, 3]).detach().norm(dim=-1)
        return TermValue(energy, {"position_error_m": err})


@dataclass(frozen=True)
class PlacementEnergy(WeightedTerm):
    """Eq. 16: chamfer between the held object's placement face (posed by q_{H-1} and the in-hand
    transform) and the target-area points. ``face_height``: object points within this height of
    the object's lowest point form its placement surface P1."""

    face_height: float = 0.01
    max_points: int = 256
    name: str = "place"

    def __call__(self, kin: TrajectoryKinematics, observation, task: PlaceTask) -> TermValue:
        dtype, device = kin.q.dtype, kin.q.device

        def face_and_target():
            pts = torch.as_tensor(task.object_points, dtype=dtype, device=device)
            face = pts[pts[:, 2] <= pts[:, 2].min() + self.face_height][: self.max_points]
            target = torch.as_tensor(task.target_points, dtype=dtype, device=device)
            step = max(1, len(target) // self.max_points)
            return face, target[::step][None]

        face, target = kin.cached("place_points", face_and_target)
        tcp_from_object = torch.tensor(task.tcp_from_object, dtype=dtype, device=device)
        obj = kin.final_tcp @ tcp_from_object  # (B, 4, 4)
        posed = face @ obj[:, :3, :3].transpose(-1, -2) + obj[:, None, :3, 3]
        centre = torch.as_tensor(task.target_box.center[:2], dtype=dtype, device=device)
        return TermValue(chamfer_squared(posed, target), {"xy_offset_m": (obj[:, :2, 3] - centre).detach().norm(dim=-1)})


@dataclass(frozen=True)
class AnalyticGraspEnergy(WeightedTerm):
    """Grasp energy fallback: the nearest candidate grasp's position² + w·rotation² (zero on a candidate).

    rotation term: ||R - R_k||_F² / 4 (= 1 - cos θ for a rotation θ apart) with each candidate also
    taken finger-swapped (a parallel-jaw grasp is symmetric under a half turn about its approach).
    """

    rotation_weight: float = 0.05
    name: str = "grasp"

    def __call__(self, kin: TrajectoryKinematics, observation, task: GraspTask) -> TermValue:
        dtype, device = kin.q.dtype, kin.q.device
        cands = kin.cached("grasp_cands", lambda: with_finger_swaps(torch.as_tensor(task.grasp_poses, dtype=dtype,
                                                                                      device=device)))
        tcp = kin.final_tcp
        d, pos = pose_distance_sq(tcp, cands, self.rotation_weight)  # (B, 2K)
        energy, best = d.min(dim=-1)
        return TermValue(energy, {"position_error_m": pos.detach().gather(1, best[:, None])[:, 0].sqrt()})
