"""What the physics check simulates, in the robot-centric frame (the base frame at the start of planning).

A ``PhysicsScene`` is built from the layout's privileged geometry (layout seed -> boxes and meshes),
never from the scan: furniture and walls as static boxes, the other objects as static meshes, the
floor as a plane, and one free body: the grasp target at its layout pose, or the held object of a
placement (attached at its in-hand transform when the simulation starts).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import trimesh

from ..tasks import TargetBox

# Plausible bulk densities (kg/m³) of the object categories' watertight parts: filled bottles and
# cans ~ water, ceramic cups / mugs / bowls / plates, an aluminium pan, a wooden utensil, foam.
DENSITY = {"box": 300.0, "bottle": 900.0, "can": 1000.0, "cup": 2000.0, "mug": 2000.0, "bowl": 2000.0,
           "plate": 2000.0, "pan": 2700.0, "utensil": 700.0, "sponge": 60.0, "shaker": 1000.0, "statue": 1500.0}
MASS_RANGE_KG = (0.02, 2.0)


@dataclass(frozen=True)
class StaticBox:
    """A static box: centre (3,), full size (3,), yaw about z (rad)."""

    name: str
    center: np.ndarray
    size: np.ndarray
    yaw: float = 0.0

    def __post_init__(self):
        c, s = np.asarray(self.center, np.float64), np.asarray(self.size, np.float64)
        if c.shape != (3,) or s.shape != (3,) or not (np.isfinite(c).all() and (s > 0).all()):
            raise ValueError(f"StaticBox {self.name!r}: centre must be finite (3,) and size positive (3,), got {c}, {s}")
        object.__setattr__(self, "center", c)
        object.__setattr__(self, "size", s)


@dataclass(frozen=True)
class StaticMesh:
    """A static mesh (simulated as its convex hull): vertices (V, 3) in the scene frame, faces (F, 3)."""

    name: str
    vertices: np.ndarray
    faces: np.ndarray

    def __post_init__(self):
        v, f = np.asarray(self.vertices, np.float64), np.asarray(self.faces, np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or len(v) < 4 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"StaticMesh {self.name!r}: need vertices (V>=4, 3) and faces (F, 3), got {v.shape}, {f.shape}")
        object.__setattr__(self, "vertices", v)
        object.__setattr__(self, "faces", f)


@dataclass(frozen=True)
class SimObject:
    """The free body: parts (watertight meshes in the object frame, z = 0 its resting face),
    pose (4, 4) scene <- object, mass (kg), category."""

    category: str
    parts: tuple[trimesh.Trimesh, ...]
    pose: np.ndarray
    mass: float

    def __post_init__(self):
        T = np.asarray(self.pose, np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError(f"SimObject pose must be a finite (4, 4) transform, got shape {T.shape}")
        if not self.parts:
            raise ValueError("SimObject needs at least one mesh part")
        if not self.mass > 0:
            raise ValueError(f"SimObject mass must be > 0, got {self.mass}")
        object.__setattr__(self, "pose", T)

    @property
    def mesh(self) -> trimesh.Trimesh:
        return trimesh.util.concatenate(list(self.parts))

    @property
    def extents(self) -> np.ndarray:
        return self.mesh.extents.copy()


@dataclass(frozen=True)
class PhysicsScene:
    """Everything simulated besides the robot.

    task: "grasp" or "place". object_from_tcp: (4, 4) in-hand transform of a placement (object <-
    TCP, as PlaceTask), None for grasping. target_box: the placement area (scene frame);
    support_height: its support surface z. floor: a plane at z = 0.
    """

    task: str
    obj: SimObject
    boxes: tuple[StaticBox, ...] = ()
    meshes: tuple[StaticMesh, ...] = ()
    object_from_tcp: np.ndarray | None = None
    target_box: TargetBox | None = None
    support_height: float | None = None
    floor: bool = True

    def __post_init__(self):
        if self.task not in ("grasp", "place"):
            raise ValueError(f"PhysicsScene task must be 'grasp' or 'place', got {self.task!r}")
        if self.task == "place" and (self.object_from_tcp is None or self.target_box is None or self.support_height is None):
            raise ValueError("a placement scene needs object_from_tcp, target_box and support_height")


def plausible_mass(category: str, parts) -> float:
    """Mass (kg) of an object from its parts' volume and the category's density, clipped to MASS_RANGE_KG."""
    if category not in DENSITY:
        raise ValueError(f"no density for object category {category!r}; known: {', '.join(DENSITY)}")
    volume = float(sum(abs(p.volume) for p in parts))
    return float(np.clip(DENSITY[category] * volume, *MASS_RANGE_KG))


def _planar(x: float, y: float, yaw: float) -> np.ndarray:
    from ..data.problems import planar_matrix

    return planar_matrix(x, y, yaw)


@lru_cache(maxsize=4)
def _layout(seed: int):
    from ..data.layouts import generate_layout

    return generate_layout(int(seed))


def _near(center_xy: np.ndarray, half_diag: float, keep_near: np.ndarray, radius: float) -> bool:
    return bool((np.linalg.norm(keep_near - center_xy, axis=-1) - half_diag).min() <= radius)


def scene_from_record(rec: dict, task_name: str, trajectory: np.ndarray | None = None,
                      radius: float = 2.5) -> PhysicsScene:
    """The physics scene of a dataset record (test sets, training shards) in its base frame at the start.

    task_name: "grasp" or "place". trajectory (H, 10): robot-centric, its base path decides which
    static geometry is kept (within ``radius`` of the path or the target); None keeps it all.
    """
    from ..data.objects import make_object

    if task_name not in ("grasp", "place"):
        raise ValueError(f"physics checks exist for 'grasp' and 'place', got {task_name!r}")
    layout = _layout(int(rec["layout_seed"]))
    start = np.asarray(rec["start"], np.float64)
    base_from_world = np.linalg.inv(_planar(*start))
    target_id = str(rec["object_id"]) if task_name == "grasp" else None
    if task_name == "grasp":
        placed = layout.object(target_id)
        focus_world = placed.pose[:3, 3]
    else:
        focus_world = np.asarray(rec["target_center"], np.float64)
    focus = base_from_world[:3, :3] @ focus_world + base_from_world[:3, 3]
    keep = [focus[:2]]
    if trajectory is not None:
        keep.append(np.asarray(trajectory, np.float64)[:, :2])
    keep_near = np.vstack(keep) if trajectory is not None else None
    yaw0 = float(start[2])
    boxes, meshes = [], []
    for i, part in enumerate(layout.parts):
        if part.group == "floor":
            continue
        if part.group == "object":
            if part.owner == target_id:
                continue
            v = part.mesh.vertices @ base_from_world[:3, :3].T + base_from_world[:3, 3]
            lo, hi = v.min(0), v.max(0)
            if keep_near is not None and not _near((lo[:2] + hi[:2]) / 2, float(np.linalg.norm(hi[:2] - lo[:2]) / 2),
                                                   keep_near, radius):
                continue
            meshes.append(StaticMesh(f"{part.owner}_{i}", v, part.mesh.faces))
            continue
        if part.box is None:
            raise ValueError(f"layout part {part.owner!r} ({part.group}) has no analytic box")
        cx, cy, cz, sx, sy, sz, yaw = part.box
        c = base_from_world[:3, :3] @ np.array([cx, cy, cz]) + base_from_world[:3, 3]
        if keep_near is not None and not _near(c[:2], 0.5 * float(np.hypot(sx, sy)), keep_near, radius):
            continue
        boxes.append(StaticBox(f"{part.owner}_{i}", c, np.array([sx, sy, sz]), float(yaw) - yaw0))
    if task_name == "grasp":
        spec = placed.spec
        obj = SimObject(spec.category, spec.parts, base_from_world @ placed.pose, plausible_mass(spec.category, spec.parts))
        return PhysicsScene("grasp", obj, tuple(boxes), tuple(meshes))
    spec = make_object(str(rec["object_category"]), int(rec["object_seed"]))
    # The pose is set at the start of the simulation from the in-hand transform and q0.
    obj = SimObject(spec.category, spec.parts, np.eye(4), plausible_mass(spec.category, spec.parts))
    c = base_from_world[:3, :3] @ np.asarray(rec["target_center"], np.float64) + base_from_world[:3, 3]
    box = TargetBox(c, np.asarray(rec["target_size"], np.float64), float(rec["target_yaw"]) - yaw0)
    return PhysicsScene("place", obj, tuple(boxes), tuple(meshes), np.asarray(rec["object_from_tcp"], np.float64),
                        box, float(c[2]))
