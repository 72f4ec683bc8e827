"""Task sampling in a layout: grasp and placement problems with a start state, in the expert's terms.

A ``Problem`` carries what the expert needs (start, goal candidates, privileged collision
geometry) and what a dataset record stores (the parameters that regenerate the task). Goal reaching
reuses grasp problems (the final TCP pose becomes the goal), as in the paper.
Everything is deterministic from (layout seed, task seed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import torch

from ..robot.geometry import planar_matrix  # noqa: F401  (re-exported)
from ..robot.model import RobotModel, home_configuration
from ..tasks import TaskType
from .base_path import BaseRoadmap
from .config import TaskConfig
from .grasps import PlacedObjectSDF, grasp_candidates, object_sdf
from .layouts import Layout
from .objects import CATEGORIES, ObjectSpec, make_object
from .voxels import CompositeSDF, LayoutGeometry


@dataclass
class Problem:
    """One planning problem (world quantities float64; base-frame ones marked).

    start: (x, y, yaw) world pose of the base at the start; q0 (10,) robot-centric start.
    goals: (K, 4, 4) base-frame TCP goal candidates; retreat: (K, 3) base-frame unit directions from
    each goal to its pre-goal (approach path). obstacles: world SDF of what must keep the margin;
    target: (PlacedObjectSDF, object id) of the grasped object (must not be penetrated) or None.
    held_points: (M, 3) points of the held object in the TCP frame (placement) or None.
    """

    type: TaskType
    layout_seed: int
    task_seed: int
    start: np.ndarray
    q0: np.ndarray
    goals: np.ndarray
    retreat: np.ndarray
    obstacles: CompositeSDF
    target: tuple | None = None
    held_points: np.ndarray | None = None
    params: dict = field(default_factory=dict)
    roadmap: BaseRoadmap | None = None

    @property
    def world_from_base(self) -> np.ndarray:
        return planar_matrix(*self.start)


class ProblemSampler:
    """Samples problems in one layout; reasons for failed samples are returned, not raised."""

    def __init__(self, robot: RobotModel, geometry: LayoutGeometry, config: TaskConfig):
        self.robot, self.geo, self.cfg = robot, geometry, config
        self.layout: Layout = geometry.layout
        self._obstacles = geometry.obstacles()
        self.roadmap = BaseRoadmap.from_layout(geometry)
        self._home = home_configuration(torch.float64).numpy()

    # ------------------------------------------------------------------ shared pieces
    def reachable(self, xy: np.ndarray) -> bool:
        """Some free floor cell for the base lies within the arm's horizontal reach of ``xy``."""
        return len(self.roadmap.cells_near(np.asarray(xy)[None], 0.3, self.cfg.reach)[0]) > 0

    def _start_state(self, r: np.random.Generator, target_xy: np.ndarray, obstacles: CompositeSDF,
                     held_points: np.ndarray | None = None, tries: int = 40):
        """Collision-free base pose 1..3 m from ``target_xy`` and an arm near home, or None."""
        W, D, _ = self.layout.room
        lo, hi = self.cfg.start_distance
        for _ in range(tries):
            dist, ang = r.uniform(lo, hi), r.uniform(-np.pi, np.pi)
            xy = target_xy + dist * np.array([np.cos(ang), np.sin(ang)])
            if not (0.35 < xy[0] < W - 0.35 and 0.35 < xy[1] < D - 0.35):
                continue
            bearing = np.arctan2(*(target_xy - xy)[::-1])
            yaw = float(np.angle(np.exp(1j * (bearing + r.uniform(-0.6, 0.6) * np.pi))))
            q0 = self._home.copy()
            q0[3:] += r.normal(0.0, self.cfg.arm_noise, 7)
            lim = self.robot.joint_limits(torch.float64).numpy()
            q0 = np.clip(q0, lim[:, 0] + 0.05, lim[:, 1] - 0.05)
            q0[:3] = 0.0
            if self._state_free(np.array([xy[0], xy[1], yaw]), q0, obstacles, held_points):
                return np.array([xy[0], xy[1], yaw]), q0
        return None

    def _state_free(self, start, q0, obstacles, held_points) -> bool:
        q = torch.as_tensor(q0, dtype=torch.float32)
        poses = self.robot.link_poses(q)
        pts = self.robot.surface_points(q, 512, poses=poses)
        if held_points is not None:
            T = self.robot.tcp_pose(q, poses)
            pts = torch.cat([pts, torch.as_tensor(held_points, dtype=torch.float32) @ T[:3, :3].T + T[:3, 3]])
        Twb = torch.as_tensor(planar_matrix(*start), dtype=torch.float32)
        world = pts @ Twb[:3, :3].T + Twb[:3, 3]
        if float(obstacles.query(world).min()) < self.cfg.start_clearance:
            return False
        return float(self.robot.self_collision_distance(q, poses)) > 0.01

    def _wrist_free(self, T_world: np.ndarray, sdf_fn, margin: float = 0.06) -> np.ndarray:
        """(K,) bool: the space behind the gripper (where flange, bracelet and wrist go, 0.16-0.36 m
        back along the approach axis) is clear by ``margin``; prunes candidates the arm cannot take."""
        d = np.linspace(0.16, 0.36, 6)
        pts = T_world[:, None, :3, 3] - d[None, :, None] * T_world[:, None, :3, 2]
        return (sdf_fn(torch.as_tensor(pts, dtype=torch.float32)).amin(-1) > margin).numpy()

    def _gripper_free(self, T_world: np.ndarray, sdf_fn, margin: float) -> np.ndarray:
        g = self.robot.gripper_points_at_pose(torch.as_tensor(T_world, dtype=torch.float32), 128)
        return (sdf_fn(g).amin(-1) > margin).numpy()

    # ------------------------------------------------------------------ grasping
    def grasp(self, task_seed: int, object_id: str | None = None) -> Problem | str:
        """A grasp problem, or the reason string why none could be made."""
        r = np.random.default_rng([self.layout.seed, task_seed, 1])
        candidates = [o for o in self.layout.objects
                      if self.cfg.min_object_height <= o.pose[2, 3] <= self.cfg.max_object_height
                      and self.reachable(o.pose[:2, 3])]
        if object_id is None:
            if not candidates:
                return "no_target"
            obj = candidates[int(r.integers(len(candidates)))]
        else:
            obj = self.layout.object(object_id)
        local = grasp_candidates(obj.spec)
        if len(local) == 0:
            return "no_grasp"
        T = obj.pose @ local  # world
        approach = T[:, :3, 2]
        T = T[approach[:, 2] < 0.3]  # top or side, never from below
        if len(T) == 0:
            return "no_grasp"
        obstacles = self.geo.without_object(obj.object_id)
        target_fn = PlacedObjectSDF(object_sdf(obj.spec.category, obj.spec.seed), obj.pose)
        free = self._gripper_free(T, obstacles.query, 0.022)
        pre = T.copy()
        pre[:, :3, 3] -= self.cfg.approach_distance * T[:, :3, 2]
        free &= self._gripper_free(pre, lambda p: torch.minimum(obstacles.query(p), target_fn(p)), 0.015)
        free &= self._wrist_free(T, lambda p: torch.minimum(obstacles.query(p), target_fn(p)))
        T = T[free]
        if len(T) == 0:
            return "no_free_grasp"
        T = T[r.permutation(len(T))[: self.cfg.max_candidates]]
        st = self._start_state(r, obj.pose[:2, 3], self._obstacles)
        if st is None:
            return "no_start"
        start, q0 = st
        inv = np.linalg.inv(planar_matrix(*start))
        goals = inv @ T
        return Problem(TaskType.GRASP, self.layout.seed, task_seed, start, q0, goals, -goals[:, :3, 2],
                       obstacles, target=(target_fn, obj.object_id), params={"object_id": obj.object_id},
                       roadmap=self.roadmap)

    # ------------------------------------------------------------------ placement
    def place(self, task_seed: int) -> Problem | str:
        """A placement problem: a held object (new instance) goes onto a free area of a support."""
        r = np.random.default_rng([self.layout.seed, task_seed, 2])
        cat = str(r.choice(CATEGORIES))
        spec: ObjectSpec = make_object(cat, int(r.integers(2**31)))
        local = grasp_candidates(spec)
        if len(local) == 0:
            return "no_grasp"
        object_from_tcp = local[int(r.integers(len(local)))]
        tcp_from_object = np.linalg.inv(object_from_tcp)
        held = spec.mesh.sample(256, seed=int(r.integers(2**31))) @ tcp_from_object[:3, :3].T + tcp_from_object[:3, 3]
        supports = [s for s in self.layout.supports
                    if self.cfg.min_object_height <= s.center[2] <= self.cfg.max_object_height
                    and s.clearance > spec.height + 0.08 and min(s.size) > 2 * spec.footprint_radius + 0.04]
        if not supports:
            return "no_support"
        rad = spec.footprint_radius
        for _ in range(24):
            sup = supports[int(r.integers(len(supports)))]
            uv = r.uniform(-sup.size / 2 + rad + 0.02, sup.size / 2 - rad - 0.02)
            xy = sup.world_xy(uv[None])[0]
            if not self.reachable(xy):
                continue
            z = sup.center[2] + self.cfg.place_height
            yaws = r.uniform(-np.pi, np.pi) + np.arange(8) * (2 * np.pi / 8)
            obj_T = np.stack([planar_matrix(xy[0], xy[1], y) for y in yaws])
            obj_T[:, 2, 3] = z
            pts = torch.as_tensor(spec.mesh.sample(256, seed=int(r.integers(2**31))), dtype=torch.float32)
            Tt = torch.as_tensor(obj_T, dtype=torch.float32)
            world = pts @ Tt[:, :3, :3].transpose(-1, -2) + Tt[:, None, :3, 3]
            ok = (self._obstacles.query(world).amin(-1) > 0.004).numpy()
            tcp = obj_T @ object_from_tcp
            ok &= tcp[:, 2, 2] < 0.3  # the gripper never approaches from below
            ok &= self._gripper_free(tcp, self._obstacles.query, 0.022)
            ok &= self._wrist_free(tcp, self._obstacles.query)
            if ok.any():
                break
        else:
            return "no_free_area"
        tcp = tcp[ok]
        st = self._start_state(r, xy, self._obstacles, held_points=held)
        if st is None:
            return "no_start"
        start, q0 = st
        inv = np.linalg.inv(planar_matrix(*start))
        goals = inv @ tcp
        up = np.tile([0.0, 0.0, 1.0], (len(goals), 1))
        size = 2 * rad + 0.04
        params = {
            "object_category": cat, "object_seed": spec.seed, "object_from_tcp": object_from_tcp,
            "support": sup.name, "target_center": np.array([xy[0], xy[1], sup.center[2]]),
            "target_size": np.array([size, size, spec.height]), "target_yaw": float(sup.yaw),
        }
        return Problem(TaskType.PLACE, self.layout.seed, task_seed, start, q0, goals, up, self._obstacles,
                       held_points=held, params=params, roadmap=self.roadmap)
