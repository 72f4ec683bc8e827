"""Kinematics of a trajectory batch, computed once per guidance step and shared by every term.

Lazy: terms that only need the last waypoint (the task energies) trigger FK of that waypoint
alone; the full (B, H) FK runs only when a term asks for the surface points or all poses, and then
once for all of them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import torch

from ..robot import RobotModel


@dataclass
class TrajectoryKinematics:
    """FK of a batch of trajectories q (B, H, 10) in the robot-centric base frame, shared by all terms.

    poses: (B, H, F, 4, 4) frame poses; surface: (B, H, N, 3) robot surface points (N =
    surface_points); final_tcp: (B, 4, 4); step_index: the denoising index, for noise-conditioned terms. ``robot`` gives access to derived quantities (spheres).
    """

    q: torch.Tensor
    robot: RobotModel
    surface_points: int = 128
    step_index: int | None = None  # the denoising index i of this evaluation (None: outside sampling)
    _cache: dict = field(default_factory=dict, repr=False)

    @classmethod
    def compute(cls, robot: RobotModel, q: torch.Tensor, surface_points: int, step_index: int | None = None,
                poses: torch.Tensor | None = None, final_tcp: torch.Tensor | None = None) -> TrajectoryKinematics:
        """poses: the frame poses (B, H, F, 4, 4) of q when they are already known (not recomputed);
        final_tcp: the same for the TCP poses (B, 4, 4) of the last waypoint."""
        kin = cls(q=q, robot=robot, surface_points=surface_points, step_index=step_index)
        if poses is not None:
            kin._cache["poses"] = poses
        if final_tcp is not None:
            kin._cache["final_tcp"] = final_tcp
        return kin

    def cached(self, key: str, fn):
        """Memoise a derived tensor (e.g. self-collision distances) for this step."""
        if key not in self._cache:
            self._cache[key] = fn()
        return self._cache[key]

    @property
    def poses(self) -> torch.Tensor:
        return self.cached("poses", lambda: self.robot.link_poses(self.q))

    @property
    def surface(self) -> torch.Tensor:
        return self.cached("surface", lambda: self.robot.surface_points(self.q, self.surface_points, poses=self.poses))

    @property
    def tcp(self) -> torch.Tensor:
        """(B, H, 4, 4) TCP poses."""
        return self.robot.tcp_pose(self.q, poses=self.poses)

    @property
    def final_tcp(self) -> torch.Tensor:
        """(B, 4, 4) TCP pose at the last waypoint (FK of that waypoint alone unless all poses exist)."""
        if "poses" in self._cache:
            return self.tcp[:, -1]
        return self.cached("final_tcp", lambda: self.robot.tcp_pose(self.q[:, -1]))
