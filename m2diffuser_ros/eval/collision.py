"""Collision models the benchmark checks trajectories against, in the robot-centric base frame.

A ``CollisionModel`` answers signed distances (m, negative inside) of base-frame points to the
scene and, separately, to the task's target object (the grasp target may be touched at the last
waypoint; the grasp check judges that contact). For the committed test sets it is the layout's
ground truth: the voxelised meshes of the data package (``SceneSDF.from_occupancy``, 2 cm) with the
target object's fine SDF (5 mm); for hand-made scenes any callable will do (an analytic box, a
``SceneSDF``). The floor is a plane for points off the base body, as in the planner's costs.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

DistanceFn = Callable[[torch.Tensor], torch.Tensor]  # points (..., 3) -> signed distance (...)


class WorldQuery:
    """Wrap a world-frame distance function for base-frame points: world_from_base (4, 4)."""

    def __init__(self, query: DistanceFn, world_from_base: np.ndarray):
        self.query_world = query
        self.world_from_base = np.asarray(world_from_base, dtype=np.float64)
        if self.world_from_base.shape != (4, 4):
            raise ValueError(f"world_from_base must be (4, 4), got {self.world_from_base.shape}")

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        T = torch.as_tensor(self.world_from_base, dtype=points.dtype, device=points.device)
        return self.query_world(points @ T[:3, :3].T + T[:3, 3])


@dataclass(frozen=True)
class CollisionModel:
    """Signed distances of base-frame points: ``scene`` (everything but the target), ``target``
    (the grasp/goal object, or None), the floor plane z = ``floor_height`` (None: no floor) for
    points not on the base body. ``source``: "ground_truth" or "scan" (said in the tables)."""

    scene: DistanceFn
    target: DistanceFn | None = None
    floor_height: float | None = 0.0
    source: str = "ground_truth"

    def distance(self, points: torch.Tensor, on_base: torch.Tensor | None = None,
                 include_target: bool = True) -> torch.Tensor:
        """Signed distance (...) of points (..., N, 3); on_base (N,) bool marks points the floor
        plane ignores (the base body stands on it)."""
        d = self.scene(points)
        if include_target and self.target is not None:
            d = torch.minimum(d, self.target(points))
        if self.floor_height is not None:
            floor = points[..., 2] - self.floor_height
            if on_base is not None:
                floor = torch.where(on_base.to(points.device), torch.full_like(floor, float("inf")), floor)
            d = torch.minimum(d, floor)
        return d

    def robot_distance(self, robot, surface: torch.Tensor, include_target: bool = True) -> torch.Tensor:
        """Signed distance (..., N) of robot surface points (..., N, 3) from ``robot.surface_points``."""
        on_base = torch.as_tensor(robot.surface_points_on_base(surface.shape[-2]))
        return self.distance(surface, on_base, include_target)


def scan_collision_model(observation, floor_height: float | None = 0.0) -> CollisionModel:
    """The planner's own view: the observation's scan SDF (target object included) and the floor."""
    return CollisionModel(scene=observation.sdf.query, target=None, floor_height=floor_height, source="scan")
