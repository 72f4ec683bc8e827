"""Procedural household layouts: a walled room with furniture, supports and objects on them.

A layout is a pure function of its seed. Seen and unseen layouts are two disjoint seed ranges
(``layout_seeds``), so no unseen layout can ever enter training. The world frame has its origin in
a room corner, x/y along the walls, z up, the floor at z = 0.

Furniture is built from boxes (kept as analytic boxes so voxelisation is exact and fast); objects
are the meshes of ``objects.py`` posed on support surfaces.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
import trimesh

from .objects import CATEGORIES, ObjectSpec, make_object
from .surface import SurfaceSampler

FAMILIES = ("seen", "unseen")
UNSEEN_SEED_OFFSET = 1_000_000
WALL_THICKNESS = 0.1
WALL_HEIGHT = 2.4


def layout_seeds(family: str, count: int) -> list[int]:
    """The layout seeds of a family: seen 0 .. count-1, unseen 1e6 .. 1e6+count-1 (disjoint)."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    if count < 1 or count > UNSEEN_SEED_OFFSET:
        raise ValueError(f"layout count must be in [1, {UNSEEN_SEED_OFFSET}], got {count}")
    start = 0 if family == "seen" else UNSEEN_SEED_OFFSET
    return list(range(start, start + count))


def family_of(seed: int) -> str:
    return "seen" if seed < UNSEEN_SEED_OFFSET else "unseen"


def layout_id(seed: int) -> str:
    return f"{family_of(seed)}-{seed:07d}"


def parse_layout_id(name: str) -> int:
    family, _, num = name.partition("-")
    seed = int(num)
    if family not in FAMILIES or family_of(seed) != family:
        raise ValueError(f"malformed layout id {name!r}")
    return seed


@dataclass(frozen=True)
class Part:
    """One solid of the scene in world coordinates.

    group: "floor", "wall", "furniture" or "object"; owner: furniture or object id.
    box: (cx, cy, cz, sx, sy, sz, yaw) for analytic boxes, None for general meshes.
    """

    owner: str
    group: str
    mesh: trimesh.Trimesh
    box: tuple[float, ...] | None = None

    @cached_property
    def surface(self) -> SurfaceSampler:
        """The mesh's surface sampler (scan simulation), built on first use."""
        return SurfaceSampler(self.mesh)


@dataclass(frozen=True)
class Support:
    """A horizontal surface objects rest on: centre (3,) at the surface, size (2,), yaw, free height."""

    name: str
    owner: str
    center: np.ndarray
    size: np.ndarray
    yaw: float
    clearance: float

    def local_xy(self, xy: np.ndarray) -> np.ndarray:
        """World (N, 2) -> support-local (N, 2) coordinates."""
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        d = np.asarray(xy) - self.center[:2]
        return d @ np.array([[c, -s], [s, c]])

    def world_xy(self, uv: np.ndarray) -> np.ndarray:
        c, s = np.cos(self.yaw), np.sin(self.yaw)
        return np.asarray(uv) @ np.array([[c, s], [-s, c]]) + self.center[:2]


@dataclass(frozen=True)
class PlacedObject:
    """An object instance resting on a support: id, geometry, world pose (4, 4)."""

    object_id: str
    spec: ObjectSpec
    pose: np.ndarray
    support: str

    @cached_property
    def world_mesh(self) -> trimesh.Trimesh:
        return self.spec.mesh.copy().apply_transform(self.pose)


@dataclass(frozen=True)
class Layout:
    """A generated household room."""

    seed: int
    room: tuple[float, float, float]
    parts: tuple[Part, ...]
    supports: tuple[Support, ...]
    objects: tuple[PlacedObject, ...]
    furniture: tuple[str, ...] = field(default=())

    @property
    def layout_id(self) -> str:
        return layout_id(self.seed)

    @property
    def family(self) -> str:
        return family_of(self.seed)

    def object(self, object_id: str) -> PlacedObject:
        for o in self.objects:
            if o.object_id == object_id:
                return o
        raise KeyError(f"layout {self.layout_id} has no object {object_id!r}")

    def support(self, name: str) -> Support:
        for s in self.supports:
            if s.name == name:
                return s
        raise KeyError(f"layout {self.layout_id} has no support {name!r}")

    @cached_property
    def object_parts(self) -> dict[str, list[Part]]:
        out: dict[str, list[Part]] = {}
        for p in self.parts:
            if p.group == "object":
                out.setdefault(p.owner, []).append(p)
        return out


# ---------------------------------------------------------------------------------- builders
def _box_part(owner: str, group: str, center, size, yaw: float = 0.0) -> Part:
    T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    T[:3, 3] = center
    mesh = trimesh.creation.box(extents=size, transform=T)
    return Part(owner, group, mesh, (*map(float, center), *map(float, size), float(yaw)))


class _Builder:
    """Furniture in a local frame (origin on the floor at the footprint centre, x length, y depth,
    front towards +y), then posed in the world by (x, y, yaw)."""

    def __init__(self, owner: str, pose: tuple[float, float, float]):
        self.owner, self.pose = owner, pose
        self.parts: list[Part] = []
        self.supports: list[Support] = []

    def _world(self, local):
        x, y, yaw = self.pose
        c, s = np.cos(yaw), np.sin(yaw)
        return np.array([x + c * local[0] - s * local[1], y + s * local[0] + c * local[1], local[2]])

    def box(self, center, size):
        self.parts.append(_box_part(self.owner, "furniture", self._world(center), size, self.pose[2]))

    def support(self, center_xy, size_xy, z, clearance):
        name = f"{self.owner}/s{len(self.supports)}"
        c = self._world([center_xy[0], center_xy[1], z])
        self.supports.append(Support(name, self.owner, c, np.asarray(size_xy, float), float(self.pose[2]), float(clearance)))


def _table(b: _Builder, L, D, H, r):
    b.box([0, 0, H - 0.02], [L, D, 0.04])
    for sx in (-1, 1):
        for sy in (-1, 1):
            b.box([sx * (L / 2 - 0.06), sy * (D / 2 - 0.06), (H - 0.04) / 2], [0.05, 0.05, H - 0.04])
    b.support([0, 0], [L - 0.1, D - 0.1], H, 1.0)


def _desk(b, L, D, H, r):
    b.box([0, 0, H - 0.015], [L, D, 0.03])
    for sx in (-1, 1):
        b.box([sx * (L / 2 - 0.015), 0, (H - 0.03) / 2], [0.03, D, H - 0.03])
    b.box([0, -D / 2 + 0.02, H * 0.55], [L - 0.06, 0.02, H * 0.5])
    b.support([0, 0], [L - 0.1, D - 0.1], H, 1.0)


def _counter(b, L, D, H, r):
    b.box([0, -0.03, (H - 0.04) / 2], [L, D - 0.06, H - 0.04])
    b.box([0, 0, H - 0.02], [L, D, 0.04])
    clearance = 1.0
    if r.random() < 0.5:  # wall cabinet above the counter
        z0 = H + r.uniform(0.5, 0.6)
        b.box([0, -D / 2 + 0.18, z0 + 0.35], [L, 0.35, 0.7])
        clearance = z0 - H
    b.support([0, 0.02], [L - 0.1, D - 0.14], H, clearance)


def _shelf(b, L, D, H, r):
    t = 0.02
    for sx in (-1, 1):
        b.box([sx * (L / 2 - t / 2), 0, H / 2], [t, D, H])
    b.box([0, -D / 2 + t / 2, H / 2], [L - 2 * t, t, H])
    levels = [0.05]
    while levels[-1] < H - 0.45:
        levels.append(levels[-1] + r.uniform(0.3, 0.42))
    levels = [z for z in levels if z < H - 0.1] + [H - t]
    for i, z in enumerate(levels):
        b.box([0, t / 2, z], [L - 2 * t, D - t, t])
        if i + 1 < len(levels) and 0.25 <= z <= 1.35:
            b.support([0, t], [L - 2 * t - 0.06, D - t - 0.08], z + t / 2, levels[i + 1] - z - t)


def _cabinet(b, L, D, H, r):
    t = 0.02
    for sx in (-1, 1):
        b.box([sx * (L / 2 - t / 2), 0, H / 2], [t, D, H])
    b.box([0, -D / 2 + t / 2, H / 2], [L - 2 * t, t, H])
    b.box([0, 0, 0.06], [L - 2 * t, D, 0.12])
    mid = H * r.uniform(0.45, 0.55)
    b.box([0, t / 2, mid], [L - 2 * t, D - t, t])
    b.box([0, 0, H - t / 2], [L, D, t])
    b.support([0, 0], [L - 0.1, D - 0.1], H, 1.0)
    b.support([0, t], [L - 2 * t - 0.06, D - t - 0.08], mid + t / 2, H - mid - 2 * t)
    b.support([0, t], [L - 2 * t - 0.06, D - t - 0.08], 0.12, mid - 0.12 - t / 2)


def _chair(b, L, D, H, r):
    seat = 0.45
    b.box([0, 0, seat - 0.02], [L, D, 0.04])
    for sx in (-1, 1):
        for sy in (-1, 1):
            b.box([sx * (L / 2 - 0.03), sy * (D / 2 - 0.03), (seat - 0.04) / 2], [0.035, 0.035, seat - 0.04])
    b.box([0, -D / 2 + 0.015, seat + 0.22], [L, 0.03, 0.44])


def _bin(b, L, D, H, r):
    b.box([0, 0, H / 2], [L, D, H])


# kind: (builder, length range, depth range, height range, against a wall)
FURNITURE = {
    "table": (_table, (1.0, 1.6), (0.7, 0.9), (0.72, 0.78), False),
    "desk": (_desk, (1.0, 1.4), (0.6, 0.7), (0.72, 0.76), True),
    "counter": (_counter, (1.2, 2.4), (0.6, 0.62), (0.88, 0.92), True),
    "shelf": (_shelf, (0.8, 1.2), (0.33, 0.4), (1.2, 1.8), True),
    "cabinet": (_cabinet, (0.8, 1.3), (0.42, 0.48), (0.8, 1.0), True),
    "bin": (_bin, (0.3, 0.4), (0.3, 0.4), (0.35, 0.5), True),
}


def _footprint(x, y, yaw, L, D, pad):
    hx, hy = (L / 2, D / 2) if round(yaw / (np.pi / 2)) % 2 == 0 else (D / 2, L / 2)
    return np.array([x - hx - pad, y - hy - pad, x + hx + pad, y + hy + pad])


def _overlaps(a, others) -> bool:
    return any(a[0] < o[2] and o[0] < a[2] and a[1] < o[3] and o[1] < a[3] for o in others)


def generate_layout(seed: int) -> Layout:
    """Build the layout of ``seed`` (deterministic; about 50 ms)."""
    r = np.random.default_rng([int(seed), 7])
    W, D = r.uniform(4.5, 7.0), r.uniform(4.5, 7.0)
    parts: list[Part] = [_box_part("floor", "floor", [W / 2, D / 2, -0.01], [W, D, 0.02])]
    t = WALL_THICKNESS
    for name, c, s in (
        ("wall_s", [W / 2, -t / 2, WALL_HEIGHT / 2], [W + 2 * t, t, WALL_HEIGHT]),
        ("wall_n", [W / 2, D + t / 2, WALL_HEIGHT / 2], [W + 2 * t, t, WALL_HEIGHT]),
        ("wall_w", [-t / 2, D / 2, WALL_HEIGHT / 2], [t, D, WALL_HEIGHT]),
        ("wall_e", [W + t / 2, D / 2, WALL_HEIGHT / 2], [t, D, WALL_HEIGHT]),
    ):
        parts.append(_box_part(name, "wall", c, s))
    supports: list[Support] = []
    footprints: list[np.ndarray] = []
    furniture: list[str] = []

    def place(kind: str, x, y, yaw, dims, pad) -> _Builder | None:
        L, Dp, H = dims
        fp = _footprint(x, y, yaw, L, Dp, pad)
        if fp[0] < -pad + 0.0 - 1e-9 or fp[1] < -pad - 1e-9 or fp[2] > W + pad + 1e-9 or fp[3] > D + pad + 1e-9:
            return None
        if _overlaps(fp, footprints):
            return None
        b = _Builder(f"{kind}_{len(furniture)}", (x, y, yaw))
        FURNITURE[kind][0](b, L, Dp, H, r)
        footprints.append(_footprint(x, y, yaw, L, Dp, 0.0) + np.array([-pad, -pad, pad, pad]) * 0.5)
        furniture.append(b.owner)
        parts.extend(b.parts)
        supports.extend(b.supports)
        return b

    wall_kinds = ["counter", "shelf", "cabinet", "desk", "shelf", "cabinet", "bin"]
    n_wall = int(r.integers(3, 6))
    for kind in list(r.choice(wall_kinds, size=n_wall, replace=True)):
        _, Lr, Dr, Hr, _ = FURNITURE[kind]
        dims = (r.uniform(*Lr), r.uniform(*Dr), r.uniform(*Hr))
        for _ in range(20):
            side = int(r.integers(4))
            along = r.uniform(dims[0] / 2 + 0.05, (W if side < 2 else D) - dims[0] / 2 - 0.05)
            off = dims[1] / 2 + 0.005
            x, y = [(along, off), (along, D - off), (off, along), (W - off, along)][side]
            yaw = [0.0, np.pi, -np.pi / 2, np.pi / 2][side]  # local +y (front) faces into the room
            if place(kind, x, y, yaw, dims, 0.05):
                break
    n_tables = int(r.integers(1, 3))
    for _ in range(n_tables):
        _, Lr, Dr, Hr, _ = FURNITURE["table"]
        dims = (r.uniform(*Lr), r.uniform(*Dr), r.uniform(*Hr))
        for _ in range(30):
            yaw = float(r.choice([0.0, np.pi / 2]))
            x, y = r.uniform(1.2, W - 1.2), r.uniform(1.2, D - 1.2)
            b = place("table", x, y, yaw, dims, 0.9)
            if b is None:
                continue
            for k in range(int(r.integers(0, 3))):  # chairs pulled out at the long sides
                side = 1 if k == 0 else -1
                c, s = np.cos(yaw), np.sin(yaw)
                dy = side * (dims[1] / 2 + 0.18)
                cx = x - s * dy + c * r.uniform(-dims[0] / 4, dims[0] / 4)
                cy = y + c * dy + s * r.uniform(-dims[0] / 4, dims[0] / 4)
                cb = _Builder(f"chair_{len(furniture)}", (cx, cy, yaw + (np.pi if side > 0 else 0.0)))
                _chair(cb, 0.42, 0.42, 0.9, r)
                furniture.append(cb.owner)
                parts.extend(cb.parts)
            break
    objects = _place_objects(r, supports, seed)
    for o in objects:
        for p in o.spec.parts:
            parts.append(Part(o.object_id, "object", p.copy().apply_transform(o.pose), None))
    return Layout(int(seed), (float(W), float(D), WALL_HEIGHT), tuple(parts), tuple(supports), tuple(objects), tuple(furniture))


def _place_objects(r: np.random.Generator, supports: list[Support], seed: int) -> list[PlacedObject]:
    objects: list[PlacedObject] = []
    for sup in supports:
        area = float(sup.size[0] * sup.size[1])
        n = int(min(r.poisson(1.0 + 3.0 * area) + 1, 6))
        placed: list[tuple[np.ndarray, float]] = []
        for _ in range(n * 6):
            if len(placed) >= n:
                break
            cat = str(r.choice(CATEGORIES))
            spec = make_object(cat, int(r.integers(2**31)))
            rad = spec.footprint_radius
            if spec.height > sup.clearance - 0.03 or 2 * rad > min(sup.size) - 0.02:
                continue
            uv = r.uniform(-sup.size / 2 + rad + 0.01, sup.size / 2 - rad - 0.01)
            xy = sup.world_xy(uv[None])[0]
            if any(np.linalg.norm(xy - q) < rad + qr + 0.04 for q, qr in placed):
                continue
            yaw = r.uniform(-np.pi, np.pi)
            T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
            T[:3, 3] = [xy[0], xy[1], sup.center[2] + 0.0005]
            objects.append(PlacedObject(f"{cat}_{len(objects)}", spec, T, sup.name))
            placed.append((xy, rad))
    return objects
