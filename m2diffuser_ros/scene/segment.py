"""A detector's box in a bare scan: the object inside it, or the support's surface inside it.

A detector reports a box looser than its object: the box takes in the surface the object stands on,
and parts of its neighbours; a place box holds the support and whatever already stands on it. Here:

- ``find_support``: the surface the box stands on, the highest horizontal layer of points that spans
  the box's footprint and a ring around it, within the box's lower half;
- ``segment_object``: what stands above that surface, clustered (points closer than
  ``cluster_distance_m`` join); the cluster nearest the box's centre is the object, with the clusters
  that overlap its footprint; a second cluster of similar size that lies wholly in the box is a second
  object, and refused;
- ``segment_support``: the support's layer inside the box, without what stands on it.

Pure numpy / scipy. Every problem is a BoxError whose message names it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


class BoxError(ValueError):
    """The box cannot give a target; the message says why."""


@dataclass(frozen=True)
class BoxSegmentConfig:
    """How a target box is segmented.

    ring_m: the ring around the box's footprint whose points help find the support (m);
    layer_m: half the thickness of a horizontal layer of points (m);
    cell_m: the grid cell (m) in which layers' coverage and clusters' sizes are counted;
    min_layer_cells: a support layer covers at least this many cells;
    layer_fraction: a support layer covers at least this fraction of the widest layer's cells;
    cluster_distance_m: points closer than this belong to one cluster (m);
    min_cluster_points: smaller clusters are noise, left as scene;
    merge_overlap: a cluster with this fraction of its points over the object's footprint (convex hull) is part of it;
    second_object_ratio: a cluster wholly inside the box, at least this fraction of the object's size
    (occupied cells), is a second object.
    """

    ring_m: float = 0.05
    layer_m: float = 0.008
    cell_m: float = 0.025
    min_layer_cells: int = 6
    layer_fraction: float = 0.5
    cluster_distance_m: float = 0.02
    min_cluster_points: int = 10
    merge_overlap: float = 0.3
    second_object_ratio: float = 0.3

    def __post_init__(self):
        positive = {k: getattr(self, k) for k in ("ring_m", "layer_m", "cell_m", "cluster_distance_m")}
        if min(positive.values()) <= 0:
            raise ValueError(f"BoxSegmentConfig needs {', '.join(positive)} > 0, got {positive}")
        if self.min_layer_cells < 1 or self.min_cluster_points < 1:
            raise ValueError(f"BoxSegmentConfig needs min_layer_cells, min_cluster_points >= 1, got {self}")
        for name in ("layer_fraction", "merge_overlap", "second_object_ratio"):
            if not 0 < getattr(self, name) <= 1:
                raise ValueError(f"BoxSegmentConfig.{name} must be in (0, 1], got {getattr(self, name)}")


@dataclass(frozen=True)
class Box:
    """An oriented box in the world frame: world <- box pose (4, 4) and its full size (3,) (m)."""

    pose: np.ndarray
    size: np.ndarray

    def local(self, points: np.ndarray) -> np.ndarray:
        """(N, 3) world points in the box frame."""
        return (np.asarray(points, np.float64) - self.pose[:3, 3]) @ self.pose[:3, :3]

    def contains(self, points: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """(N,) bool: world points (N, 3) inside the box grown by ``margin`` on every side."""
        return (np.abs(self.local(points)) <= self.size / 2.0 + margin).all(axis=1)

    @property
    def up_axis(self) -> int:
        """The box axis nearest the world's vertical."""
        return int(np.argmax(np.abs(self.pose[2, :3])))

    def horizontal_sides(self) -> tuple[float, float]:
        """The box's footprint sides (m), narrowest first: the sizes of its two most horizontal axes."""
        return tuple(sorted(float(s) for a, s in enumerate(self.size) if a != self.up_axis))

    def grown(self, margin_xy: float, margin_z: float = 0.0) -> Box:
        """The box grown by ``margin_xy`` on its most horizontal sides and ``margin_z`` on its vertical ones."""
        grow = np.where(np.arange(3) == self.up_axis, margin_z, margin_xy)
        return Box(self.pose, self.size + 2 * grow)

    def z_range(self) -> tuple[float, float]:
        """The lowest and highest world z of the box's corners (m)."""
        reach = np.abs(self.pose[2, :3]) @ (self.size / 2.0)
        return float(self.pose[2, 3] - reach), float(self.pose[2, 3] + reach)

    def describe(self) -> str:
        c = self.pose[:3, 3]
        return f"centre ({c[0]:.2f}, {c[1]:.2f}, {c[2]:.2f}) m, size {' x '.join(f'{s:.2f}' for s in self.size)} m"


@dataclass(frozen=True)
class Support:
    """A horizontal surface: its height (m), the robust spread of its points' heights (m) and how many
    grid cells it covers."""

    height: float
    spread: float
    cells: int


@dataclass(frozen=True)
class Segment:
    """What a box gave: ``indices`` (K,) into the points the segmentation got; the support (None: none
    found); ``in_box``: points in the box; ``clusters_left``: clusters in a grasp box left as scene."""

    indices: np.ndarray
    support: Support | None
    in_box: int
    clusters_left: int = 0

    def describe_support(self) -> str:
        return "no support found under it" if self.support is None else f"support at z = {self.support.height:.3f} m"


def _cells(xy: np.ndarray, cell: float) -> np.ndarray:
    """(N,) int64 key of each point's grid cell (xy (N, 2))."""
    ij = np.floor(xy / cell).astype(np.int64)
    return ij[:, 0] * 1_000_003 + ij[:, 1]


def find_support(points: np.ndarray, box: Box, margin: float, config: BoxSegmentConfig | None = None) -> Support | None:
    """The surface the box stands on, from world points (N, 3): the highest horizontal layer, within the box's
    lower half (or just below it), covering ``min_layer_cells`` and ``layer_fraction`` of the widest layer's
    cells over the box's footprint and a ring ``ring_m`` around it (a cell counts when at least a third of its
    points in those heights lie in the layer). None when there is no such layer (a wall, the air)."""
    cfg = config or BoxSegmentConfig()
    near = np.asarray(points, np.float64)[box.grown(margin + cfg.ring_m, margin + cfg.layer_m).contains(points)]
    z_lo, z_hi = box.z_range()
    lo, hi = z_lo - margin - cfg.layer_m, (z_lo + z_hi) / 2 + cfg.layer_m
    heights = np.arange(lo, hi + 1e-9, cfg.layer_m / 2)
    if len(near) == 0 or len(heights) == 0:
        return None
    cells = _cells(near[:, :2], cfg.cell_m)
    z = near[:, 2]

    def coverage(at: np.ndarray, half: float) -> np.ndarray:
        return np.array([len(np.unique(cells[np.abs(z - h) <= half])) for h in at])

    # a layer's cells: those with at least a third of their points (within the search heights) in it; a
    # wall's cells hold points at every height, an object's footprint its sides
    window = (z >= lo - cfg.layer_m) & (z <= hi + cfg.layer_m)
    _, cell_of = np.unique(cells[window], return_inverse=True)
    per_cell = np.bincount(cell_of)
    zw = z[window]
    score = np.array([np.count_nonzero(3 * np.bincount(cell_of[np.abs(zw - h) <= cfg.layer_m], minlength=len(per_cell))
                                       >= per_cell) for h in heights])
    good = score >= max(cfg.min_layer_cells, cfg.layer_fraction * score.max())
    if not good.any():
        return None
    # runs of heights above the threshold are layers (or a slab's top and bottom, closer than a layer's
    # thickness); in the highest run, the highest thin layer that covers nearly as much is the surface
    last = np.flatnonzero(good)[-1]
    first = last
    while first > 0 and good[first - 1]:
        first -= 1
    fine = np.arange(heights[first] - cfg.layer_m, heights[last] + cfg.layer_m + 1e-9, cfg.layer_m / 4)
    thin = coverage(fine, cfg.layer_m / 3)
    top = fine[np.flatnonzero(thin >= 0.9 * thin.max())[-1]]
    height = float(np.median(z[np.abs(z - top) <= cfg.layer_m / 3]))
    layer = z[np.abs(z - height) <= cfg.layer_m]
    spread = float(1.4826 * np.median(np.abs(layer - height)))
    return Support(height, spread, int(thin.max()))


def _region(points: np.ndarray, box: Box, margin: float, cfg: BoxSegmentConfig) -> np.ndarray:
    """Indices of the points in the box and the ring around it, all the segmentation looks at."""
    return np.flatnonzero(box.grown(margin + cfg.ring_m, margin + cfg.ring_m).contains(points))


def _clusters(points: np.ndarray, distance: float) -> np.ndarray:
    """(N,) cluster id of each point (N, 3): points closer than ``distance`` join (connected components)."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = len(points)
    pairs = cKDTree(points).query_pairs(distance, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs), np.int8), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _occupied(points: np.ndarray, cell: float) -> int:
    """How many cubic cells of side ``cell`` the points (N, 3) occupy: a cluster's size, whatever its density."""
    return len(np.unique(np.floor(points / cell).astype(np.int64), axis=0))


def _over_footprint(xy: np.ndarray, footprint_xy: np.ndarray) -> np.ndarray:
    """(N,) bool: points xy (N, 2) over the convex hull of footprint_xy (M, 2) (none when it is degenerate)."""
    from scipy.spatial import Delaunay, QhullError

    try:
        return Delaunay(footprint_xy).find_simplex(xy) >= 0
    except (QhullError, ValueError):
        return np.zeros(len(xy), bool)


def segment_object(points: np.ndarray, box: Box, margin: float, clearance: float,
                   config: BoxSegmentConfig | None = None) -> Segment:
    """The object in a grasp box, from world points (N, 3) (the whole scan, or at least the box and a ring
    around it): the points in the box (grown by ``margin``) more than ``clearance`` (or three times the
    support's spread) above the support, the cluster nearest the box's centre and those overlapping its
    footprint. BoxError for an empty box, nothing above the support, only noise, or two objects."""
    cfg = config or BoxSegmentConfig()
    region = _region(points, box, margin, cfg)
    pts = np.asarray(points, np.float64)[region]
    inside = np.flatnonzero(box.contains(pts, margin))
    if len(inside) == 0:
        raise BoxError(f"the box holds no scan point ({box.describe()}, margin {margin:.3f} m)")
    support = find_support(pts, box, margin, cfg)
    floor = -np.inf if support is None else support.height + max(clearance, 3.0 * support.spread)
    above = inside[pts[inside, 2] >= floor]
    if len(above) == 0:
        raise BoxError(f"nothing stands in the box above the surface it is on: its {len(inside)} scan points all lie "
                       f"within {floor - support.height:.3f} m of the support at z = {support.height:.3f} m "
                       f"({box.describe()})")
    ids = _clusters(pts[above], cfg.cluster_distance_m)
    counts = np.bincount(ids)
    kept = np.flatnonzero(counts >= cfg.min_cluster_points)
    where = f"above the {Segment(above, support, 0).describe_support()}"
    if len(kept) == 0:
        raise BoxError(f"no object in the box: the {len(above)} scan points {where} form no cluster of at least "
                       f"{cfg.min_cluster_points} points (target_boxes.segmentation.cluster_distance_m = "
                       f"{cfg.cluster_distance_m:.3f} m; {box.describe()})")
    centre = box.pose[:2, 3]
    centroids = np.array([pts[above[ids == k], :2].mean(axis=0) for k in kept])
    main = [int(kept[np.argmin(np.linalg.norm(centroids - centre, axis=1))])]
    rest = [int(k) for k in kept if k != main[0]]
    merged = True
    while merged and rest:  # clusters over the object's footprint (a handle, a lid) are part of it
        merged = False
        footprint = pts[above[np.isin(ids, main)], :2]
        for k in list(rest):
            if np.mean(_over_footprint(pts[above[ids == k], :2], footprint)) >= cfg.merge_overlap:
                main.append(k)
                rest.remove(k)
                merged = True
    obj = above[np.isin(ids, main)]
    if support is not None:  # the object's lowest centimetre, under the clearance but over its own footprint
        low = inside[(pts[inside, 2] < floor) & (pts[inside, 2] >= support.height + max(3.0 * support.spread,
                                                                                          cfg.layer_m / 4))]
        obj = np.union1d(obj, low[_over_footprint(pts[low, :2], pts[obj, :2])])
    if rest:
        _check_one_object(pts, box, margin, floor, cfg, obj, [above[ids == k] for k in rest])
    return Segment(region[obj], support, len(inside), len(rest))


def _check_one_object(points: np.ndarray, box: Box, margin: float, floor: float, cfg: BoxSegmentConfig,
                      obj: np.ndarray, others: list[np.ndarray]) -> None:
    """BoxError if another cluster lies wholly in the box (no scan point above the support outside the box
    within cluster_distance_m of it) and is at least second_object_ratio of the object's size."""
    from scipy.spatial import cKDTree

    ring = box.grown(margin + cfg.ring_m, margin + cfg.ring_m).contains(points) & ~box.contains(points, margin)
    ring &= points[:, 2] >= floor
    outside = cKDTree(points[ring]) if ring.any() else None
    size = _occupied(points[obj], cfg.cell_m)
    for idx in others:
        if outside is not None and np.isfinite(outside.query(points[idx], distance_upper_bound=cfg.cluster_distance_m)[0]).any():
            continue  # a neighbour reaching into the box: it goes on outside
        other = _occupied(points[idx], cfg.cell_m)
        if other >= cfg.second_object_ratio * size:
            a, b = (np.ptp(points[i, :2], axis=0) for i in (obj, idx))
            raise BoxError(f"the box holds two objects: beside the one nearest its centre ({len(obj)} points, "
                           f"{a[0]:.2f} x {a[1]:.2f} m) stands another wholly inside it ({len(idx)} points, "
                           f"{b[0]:.2f} x {b[1]:.2f} m); send one box per object ({box.describe()})")


def segment_support(points: np.ndarray, box: Box, margin: float, config: BoxSegmentConfig | None = None) -> Segment:
    """The support's surface in a place box, from world points (N, 3): the points in the box (grown by
    ``margin``) within the support layer's thickness of its height, not the objects standing on it.
    BoxError for an empty box or a box with no horizontal surface in its lower half."""
    cfg = config or BoxSegmentConfig()
    region = _region(points, box, margin, cfg)
    pts = np.asarray(points, np.float64)[region]
    inside = np.flatnonzero(box.contains(pts, margin))
    if len(inside) == 0:
        raise BoxError(f"the box holds no scan point ({box.describe()}, margin {margin:.3f} m)")
    support = find_support(pts, box, margin, cfg)
    if support is None:
        raise BoxError(f"no surface to place on in the box: none of its {len(inside)} scan points form a horizontal "
                       f"layer in its lower half covering {cfg.min_layer_cells} cells of {cfg.cell_m:.3f} m "
                       f"({box.describe()})")
    band = max(cfg.layer_m, 3.0 * support.spread)
    area = inside[np.abs(pts[inside, 2] - support.height) <= band]
    return Segment(region[area], support, len(inside))
