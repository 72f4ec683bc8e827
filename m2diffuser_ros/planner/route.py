"""The way around: a base route on the scan's floor map, and candidates re-laid along it.

The prior's samples drive the base along nearly straight lines; around a table the straight line goes
through the legs, and the guidance and the polish move a path by centimetres, not around the table. For
every request the floor map (scene/floor.py: the obstacles up to the arm mount, projected onto the floor)
becomes a grid graph of the cells the base clears by ``radius`` (data/base_path.BaseRoadmap, the expert's
own), and one Dijkstra search from the start gives the shortest route to any end. The ``seeded``
candidates whose base comes closest to the floor map's obstacles have their base x, y re-laid along the
route to their own end, at their own pace (the same fraction of the way at each waypoint); their yaw and
arm joints are kept, and the polish then works on them like on every other candidate. The others stay as
sampled, so the candidates do not all share one route.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..data.base_path import BaseRoadmap, downsample_any, resample, smooth
from ..guidance.terms import footprint_distance
from ..robot import RobotModel


@dataclass(frozen=True)
class RouteConfig:
    """enabled: compute the route for every request. seeded: candidates re-laid along it (those whose
    footprint comes closest to the floor map's obstacles, and only when closer than ``min_clearance``).
    radius (m): the clearance of the route's cells to the obstacles (the base is 0.50 m wide).
    factor: floor-map cells per route cell. min_clearance (m): a candidate whose footprint keeps this
    clearance everywhere is left as sampled. smoothing: Laplacian iterations on the grid path."""

    enabled: bool = True
    seeded: int = 4
    radius: float = 0.28
    factor: int = 2
    min_clearance: float = 0.02
    smoothing: int = 10

    def __post_init__(self):
        if self.seeded < 0 or self.radius <= 0 or self.factor < 1 or self.smoothing < 0:
            raise ValueError(f"RouteConfig needs seeded >= 0, radius > 0, factor >= 1, smoothing >= 0, got {self}")


def roadmap_of(observation, config: RouteConfig) -> BaseRoadmap | None:
    """The grid graph of the observation's floor map (None without a floor map)."""
    floor = getattr(observation, "floor", None)
    if floor is None:
        return None
    origin = floor.origin + 0.5 * floor.cell * (config.factor - 1)
    return BaseRoadmap(downsample_any(floor.occupied, config.factor), origin, floor.cell * config.factor, config.radius)


def relay_along(xy: np.ndarray, route: np.ndarray) -> np.ndarray:
    """(H, 2): the waypoints xy (H, 2) moved onto the polyline route (N, 2) at the same fraction of their
    own path length (a path that does not move stays put)."""
    steps = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(steps)])
    if arc[-1] < 1e-6:
        return xy.copy()
    fine = resample(route, 200)
    fine_arc = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))])
    target = arc / arc[-1] * fine_arc[-1]
    return np.stack([np.interp(target, fine_arc, fine[:, k]) for k in range(2)], -1)


def seed_along_route(robot: RobotModel, trajs: torch.Tensor, observation, config: RouteConfig,
                     spacing: float = 0.04) -> tuple[torch.Tensor, list[int], str]:
    """Candidates trajs (B, H, 10) with up to ``seeded`` of them re-laid along the route; returns
    (trajectories, the re-laid indices, a note)."""
    if not config.enabled or not config.seeded:
        return trajs, [], ""
    floor = getattr(observation, "floor", None)
    if floor is None:
        return trajs, [], ""
    with torch.no_grad():
        clearance = footprint_distance(floor, robot, trajs, spacing).amin((-1, -2)).cpu().numpy()  # (B,)
    order = [int(b) for b in np.argsort(clearance) if clearance[b] < config.min_clearance][:config.seeded]
    if not order:
        return trajs, [], "every candidate's base clears the floor map: none re-laid"
    roadmap = roadmap_of(observation, config)
    q = trajs.detach().double().cpu().numpy()
    ends = q[order, -1, :2]
    routes = roadmap.paths_from(q[0, 0, :2], ends)
    out, seeded = trajs.clone(), []
    for b, route in zip(order, routes):
        if route is None:
            continue
        route = smooth(route, config.smoothing) if len(route) > 2 else route
        xy = relay_along(q[b, :, :2], route)
        xy[0], xy[-1] = q[b, 0, :2], q[b, -1, :2]
        out[b, :, :2] = torch.as_tensor(xy, dtype=trajs.dtype, device=trajs.device)
        seeded.append(b)
    return out, seeded, f"{len(seeded)} candidates re-laid along the base route"
