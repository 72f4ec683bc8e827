"""FloorMap: the scan's obstacles below the arm mount, projected onto the floor, as a 2D signed distance.

The base body is a box standing on the floor; what it can hit is everything up to a little above its top:
table and chair legs, the bottom boards of shelves, boxes on the floor. Those points, projected onto the
floor plane, are rasterised at ``cell`` (2 cm: a 3.5 cm leg is two cells, where the 3D scene SDF's 4 cm
voxels and the guidance's 8.5 cm spacing of base points miss it), and the signed Euclidean distance to
them (negative inside) is read bilinearly. The base's clearance is the map's minimum over points filling
its footprint (``robot.footprint_points``); the planner's route searches the map's free cells.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage


@dataclass(frozen=True)
class FloorConfig:
    """enabled: build the map with every observation (false: no floor map, and no footprint term or check).
    min_height (m, base frame): the lowest scan points that count (the crop drops the floor below it).
    max_height (m, base frame): the highest (the base is 0.30 m tall, the arm's pedestal reaches 0.35 m).
    cell (m): the map's resolution."""

    enabled: bool = True
    min_height: float = 0.02
    max_height: float = 0.40
    cell: float = 0.02

    def __post_init__(self):
        if not (0 <= self.min_height < self.max_height and self.cell > 0):
            raise ValueError(f"FloorConfig needs 0 <= min_height < max_height and cell > 0, got {self}")


class FloorMap:
    """Signed 2D distance ``values`` (X, Y) in metres of cell centres ``origin + cell * (i, j)`` to the
    projected obstacles; ``occupied`` (X, Y) bool. ``query(xy (..., 2)) -> (...)``, differentiable."""

    def __init__(self, values: np.ndarray, occupied: np.ndarray, origin, cell: float, build_ms: float = 0.0):
        self.values_np = np.asarray(values, np.float32)
        self.occupied = np.asarray(occupied, bool)
        self.origin = np.asarray(origin, np.float64).reshape(2)
        self.cell = float(cell)
        self.build_ms = float(build_ms)
        self._grids: dict[tuple, torch.Tensor] = {}

    @classmethod
    def from_points(cls, points: np.ndarray, lower, upper, config: FloorConfig | None = None) -> FloorMap:
        """From obstacle points (N, 3) in the base frame, over the box lower (2+,) .. upper (2+,) in x, y."""
        start = time.perf_counter()
        config = config or FloorConfig()
        points = np.asarray(points, np.float64).reshape(-1, 3)
        lower, upper = np.asarray(lower, np.float64)[:2], np.asarray(upper, np.float64)[:2]
        shape = np.maximum(np.ceil((upper - lower) / config.cell).astype(int) + 1, 2)
        slab = points[(points[:, 2] >= config.min_height) & (points[:, 2] <= config.max_height), :2]
        ij = np.round((slab - lower) / config.cell).astype(int)
        ij = ij[((ij >= 0) & (ij < shape)).all(1)]
        occupied = np.zeros(shape, bool)
        occupied[ij[:, 0], ij[:, 1]] = True
        if occupied.any():
            half = 0.5 * config.cell  # a cell's points lie within half a cell of its centre
            outside = ndimage.distance_transform_edt(~occupied) * config.cell - half
            inside = ndimage.distance_transform_edt(occupied) * config.cell - half
            values = np.where(occupied, -inside, outside)
        else:
            values = np.full(shape, float(np.hypot(*(upper - lower))))
        return cls(values, occupied, lower, config.cell, (time.perf_counter() - start) * 1e3)

    @property
    def shape(self) -> tuple[int, int]:
        return tuple(self.values_np.shape)

    def _grid(self, like: torch.Tensor) -> torch.Tensor:
        key = (like.device, like.dtype)
        if key not in self._grids:
            self._grids[key] = torch.as_tensor(self.values_np, dtype=like.dtype, device=like.device).T[None, None]
        return self._grids[key]  # (1, 1, Y, X) for grid_sample's (x, y) order

    def query(self, xy: torch.Tensor) -> torch.Tensor:
        """Signed distance (...) at base-frame floor points xy (..., 2); outside the map: its border value."""
        grid = self._grid(xy)
        size = torch.tensor(self.shape, dtype=xy.dtype, device=xy.device)
        origin = torch.as_tensor(self.origin, dtype=xy.dtype, device=xy.device)
        normalised = 2.0 * (xy - origin) / (self.cell * (size - 1)) - 1.0  # align_corners: cell centres at ±1
        flat = normalised.reshape(1, 1, -1, 2)
        out = torch.nn.functional.grid_sample(grid, flat, mode="bilinear", padding_mode="border", align_corners=True)
        return out.reshape(xy.shape[:-1])

    def free(self, clearance: float) -> np.ndarray:
        """(X, Y) bool: cells whose distance to the obstacles exceeds ``clearance`` (m)."""
        return self.values_np > clearance

    def cell_centres(self, ij: np.ndarray) -> np.ndarray:
        """Base-frame xy (..., 2) of cell indices ij (..., 2)."""
        return self.origin + self.cell * np.asarray(ij, np.float64)

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """The nearest cell's indices (..., 2) of base-frame points xy (..., 2), clipped to the map."""
        ij = np.round((np.asarray(xy, np.float64) - self.origin) / self.cell).astype(int)
        return np.clip(ij, 0, np.asarray(self.shape) - 1)
