"""A 2D shortest path for the base: the expert's initial trajectory, and the planner's route on the scan.

Obstacles below ``z_max`` (the base body and arm mount) are projected onto the floor (a layout's voxels,
or the scan's floor map), inflated by the base radius with scipy's distance transform, and the free cells form an 8-connected grid graph
whose edges cost length x (1 + proximity penalty); scipy.sparse.csgraph's Dijkstra finds the path.
Straight lines through a table are what makes a local optimizer fail; this gets around them.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from .voxels import LayoutGeometry


class BaseRoadmap:
    """Grid graph of the free floor (x/y) of an occupancy grid ``occupied`` (X, Y) with cell centres
    ``origin + cell * (i, j)``: cells farther than ``radius`` from every occupied cell are free."""

    def __init__(self, occupied: np.ndarray, origin, cell: float, radius: float = 0.33):
        occ = np.asarray(occupied, bool)
        nx, ny = occ.shape
        self.cell = float(cell)
        self.origin = np.asarray(origin, np.float64)[:2]
        dist = ndimage.distance_transform_edt(~occ) * self.cell
        self.free = dist > radius
        self.clearance = dist
        penalty = 1.0 + 3.0 * np.exp(-(dist - radius) / 0.15)
        self.shape = occ.shape
        idx = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, w = [], [], []
        for dx, dy in ((1, 0), (0, 1), (1, 1), (1, -1)):
            j0, j1 = max(0, -dy), ny - max(0, dy)
            a = idx[0:nx - dx, j0:j1]
            b = idx[dx:nx, j0 + dy:j1 + dy]
            ok = self.free.reshape(-1)[a.reshape(-1)] & self.free.reshape(-1)[b.reshape(-1)]
            pa, pb = a.reshape(-1)[ok], b.reshape(-1)[ok]
            length = self.cell * np.hypot(dx, dy)
            rows.append(pa)
            cols.append(pb)
            w.append(length * 0.5 * (penalty.reshape(-1)[pa] + penalty.reshape(-1)[pb]))
        n = nx * ny
        self.graph = sparse.coo_matrix((np.concatenate(w), (np.concatenate(rows), np.concatenate(cols))), shape=(n, n)).tocsr()
        _, self.component = csgraph.connected_components(self.graph, directed=False)

    @classmethod
    def from_layout(cls, geometry: LayoutGeometry, z_max: float = 0.5, radius: float = 0.33, factor: int = 2) -> BaseRoadmap:
        """The free floor of a layout's voxelised geometry: voxels below ``z_max`` (the base body and arm mount)
        projected onto the floor, ``factor`` x ``factor`` voxels a cell."""
        f = geometry.frame
        kz = max(1, int(round(z_max / f.pitch)))
        occ = geometry.count[:, :, :kz].any(-1)
        return cls(downsample_any(occ, factor), f.origin[:2] + 0.5 * f.pitch * (factor - 1), f.pitch * factor, radius)

    def _node(self, xy: np.ndarray, component: int | None = None) -> int:
        """Nearest free cell to world ``xy`` (within ``component`` if given), -1 if none."""
        ij = np.round((np.asarray(xy) - self.origin) / self.cell).astype(int)
        ij = np.clip(ij, 0, np.asarray(self.shape) - 1)
        node = int(ij[0] * self.shape[1] + ij[1])
        if self.free[ij[0], ij[1]] and (component is None or self.component[node] == component):
            return node
        mask = self.free.reshape(-1)
        if component is not None:
            mask = mask & (self.component == component)
        cand = np.flatnonzero(mask)
        if len(cand) == 0:
            return -1
        cij = np.stack(np.divmod(cand, self.shape[1]), -1)
        return int(cand[np.argmin(((cij - ij) ** 2).sum(1))])

    def cells_near(self, xy: np.ndarray, r_min: float, r_max: float) -> list[np.ndarray]:
        """For each of the points (N, 2): world centres (M, 2) of free cells at distance [r_min, r_max]."""
        free = np.argwhere(self.free) * self.cell + self.origin
        out = []
        for p in np.atleast_2d(xy):
            d = np.linalg.norm(free - p, axis=1)
            out.append(free[(d >= r_min) & (d <= r_max)])
        return out

    def _xy(self, node: int) -> np.ndarray:
        return self.origin + self.cell * np.array(divmod(node, self.shape[1]), float)

    def path(self, start_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray | None:
        """(N, 2) world polyline from start to goal through free cells, or None if disconnected."""
        return self.paths_from(start_xy, np.asarray(goal_xy)[None])[0]

    def paths_from(self, start_xy: np.ndarray, goals_xy: np.ndarray) -> list[np.ndarray | None]:
        """For each goal of goals_xy (K, 2): the (N, 2) polyline from start_xy through free cells, or None if
        it is not connected to the start; one Dijkstra search for them all."""
        s = self._node(start_xy)
        if s < 0:
            return [None] * len(goals_xy)
        _, pred = csgraph.dijkstra(self.graph, directed=False, indices=s, return_predecessors=True)
        out = []
        for goal_xy in np.atleast_2d(goals_xy):
            g = self._node(goal_xy, int(self.component[s]))
            if g < 0 or (s != g and pred[g] < 0):
                out.append(None)
                continue
            nodes = [g]
            while nodes[-1] != s:
                nodes.append(int(pred[nodes[-1]]))
            pts = np.array([self._xy(n) for n in nodes[::-1]])
            out.append(np.vstack([start_xy, pts[1:-1], goal_xy]) if len(pts) > 2 else np.vstack([start_xy, goal_xy]))
        return out


def downsample_any(occupied: np.ndarray, factor: int) -> np.ndarray:
    """(X // factor, Y // factor) bool: whether any cell of each factor x factor block is occupied."""
    if factor <= 1:
        return np.asarray(occupied, bool)
    nx, ny = occupied.shape[0] // factor, occupied.shape[1] // factor
    return occupied[: nx * factor, : ny * factor].reshape(nx, factor, ny, factor).any((1, 3))


def resample(polyline: np.ndarray, count: int) -> np.ndarray:
    """(count, 2) points equally spaced by arc length along a polyline (N, 2)."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] < 1e-9:
        return np.repeat(polyline[:1], count, 0)
    t = np.linspace(0.0, s[-1], count)
    return np.stack([np.interp(t, s, polyline[:, k]) for k in range(2)], -1)


def smooth(polyline: np.ndarray, iterations: int = 20) -> np.ndarray:
    """Laplacian smoothing of the interior points (endpoints fixed)."""
    p = polyline.copy()
    for _ in range(iterations):
        p[1:-1] = 0.5 * p[1:-1] + 0.25 * (p[:-2] + p[2:])
    return p
