"""A small analytic labelled scene: boxes and spheres sampled to surface points, with exact SDFs.

Used for the bundled demo scan (``assets/demo_scan.npz``), the scene benchmark and the tests. The
demo room, in the world frame: a floor, a wall, a table with a target object (label 1) and a
placement area on its top (label 2), a closed cabinet and a ball on the floor. Boxes standing on
something are scanned without their bottom face, as a real scan would see them.

Regenerate the asset with ``python -m m2diffuser_ros.scene.synthetic --write m2diffuser_ros/assets/demo_scan.npz``.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .labels import LABEL_OBJECT, LABEL_PLACEMENT, LABEL_SCENE
from .pose import PlanarPose

_FACES = ("all", "no_bottom", "top")


@dataclass(frozen=True)
class Box:
    """Axis-aligned box: centre (3,), full size (3,); ``faces`` says which faces the scan sees."""

    center: tuple[float, float, float]
    size: tuple[float, float, float]
    label: int = LABEL_SCENE
    faces: str = "all"
    density: float = 2500.0  # points per square metre

    def sdf(self, points: np.ndarray) -> np.ndarray:
        """Exact signed distance (N,) of points (N, 3)."""
        q = np.abs(np.asarray(points, np.float64) - self.center) - 0.5 * np.asarray(self.size)
        return np.linalg.norm(np.maximum(q, 0.0), axis=-1) + np.minimum(q.max(axis=-1), 0.0)

    def sample(self, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        """Surface points (M, 3), uniform on the visible faces at ``density * scale`` per m^2."""
        center, half = np.asarray(self.center, np.float64), 0.5 * np.asarray(self.size, np.float64)
        out = []
        for axis in range(3):
            for side in (-1.0, 1.0):
                if (self.faces == "top" and not (axis == 2 and side > 0)) or (
                        self.faces == "no_bottom" and axis == 2 and side < 0):
                    continue
                others = [a for a in range(3) if a != axis]
                area = 4.0 * half[others[0]] * half[others[1]]
                n = int(round(area * self.density * scale))
                p = rng.uniform(center - half, center + half, size=(n, 3))
                p[:, axis] = center[axis] + side * half[axis]
                out.append(p)
        return np.concatenate(out) if out else np.empty((0, 3))

    def expected_points(self) -> float:
        s = np.asarray(self.size, np.float64)
        areas = {"top": s[0] * s[1], "no_bottom": s[0] * s[1] + 2 * s[2] * (s[0] + s[1])}
        return self.density * areas.get(self.faces, 2 * (s[0] * s[1] + s[2] * (s[0] + s[1])))


@dataclass(frozen=True)
class Sphere:
    center: tuple[float, float, float]
    radius: float
    label: int = LABEL_SCENE
    density: float = 2500.0

    def sdf(self, points: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(points, np.float64) - self.center, axis=-1) - self.radius

    def sample(self, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        n = int(round(self.expected_points() * scale))
        v = rng.normal(size=(n, 3))
        return np.asarray(self.center) + self.radius * v / np.linalg.norm(v, axis=1, keepdims=True)

    def expected_points(self) -> float:
        return self.density * 4.0 * np.pi * self.radius**2


@dataclass(frozen=True)
class PlacementArea:
    """Points within ``tolerance`` of height z over the rectangle centre_xy +- size_xy/2 get label 2."""

    center_xy: tuple[float, float]
    size_xy: tuple[float, float]
    z: float
    tolerance: float = 0.005

    def contains(self, points: np.ndarray) -> np.ndarray:
        inside_xy = (np.abs(points[:, :2] - self.center_xy) <= 0.5 * np.asarray(self.size_xy)).all(axis=1)
        return inside_xy & (np.abs(points[:, 2] - self.z) <= self.tolerance)


TABLE_TOP_Z = 0.75
DEMO_PRIMITIVES: tuple[Box | Sphere, ...] = (
    Box((1.0, 0.5, -0.05), (7.0, 6.0, 0.1), faces="top", density=200.0),                 # floor
    Box((1.0, 3.06, 1.1), (7.0, 0.12, 2.2), faces="no_bottom", density=600.0),           # wall
    Box((2.4, 1.2, TABLE_TOP_Z - 0.025), (1.2, 0.8, 0.05), density=6000.0),              # table top
    *(Box((2.4 + sx * 0.55, 1.2 + sy * 0.35, 0.35), (0.05, 0.05, 0.7), faces="no_bottom")
      for sx in (-1, 1) for sy in (-1, 1)),                                               # table legs
    Box((2.25, 1.05, TABLE_TOP_Z + 0.1), (0.07, 0.07, 0.2), LABEL_OBJECT, "no_bottom", 20000.0),  # target object
    Box((0.2, 2.2, 0.45), (0.5, 0.4, 0.9), faces="no_bottom", density=3000.0),           # cabinet
    Sphere((-0.5, -1.0, 0.25), 0.25, density=3000.0),                                     # ball
)
DEMO_PLACEMENT = PlacementArea(center_xy=(2.7, 1.4), size_xy=(0.3, 0.25), z=TABLE_TOP_Z)
DEMO_POSE = PlanarPose(x=1.0, y=0.4, yaw=0.3, frame_id="world", child_frame_id="base_link", stamp_ns=1_700_000_000_000_000_000)


def union_sdf(primitives, points: np.ndarray) -> np.ndarray:
    """Exact SDF (N,) of the union of primitives at points (N, 3)."""
    return np.min([p.sdf(points) for p in primitives], axis=0)


def sample_scene(primitives, rng: np.random.Generator, scale: float = 1.0,
                 placement: PlacementArea | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Surface points (N, 3) float32 and uint32 labels (N,) of the primitives (+ placement relabel)."""
    parts = [p.sample(rng, scale) for p in primitives]
    points = np.concatenate(parts).astype(np.float32)
    labels = np.concatenate([np.full(len(x), p.label, np.uint32) for p, x in zip(primitives, parts)])
    if placement is not None:
        labels[placement.contains(points) & (labels == LABEL_SCENE)] = LABEL_PLACEMENT
    return points, labels


def make_demo_scene(n_points: int | None = None, seed: int = 0, n_nonfinite: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """The demo room as world points (N, 3) float32 and labels (N,) uint32.

    n_points: scale every density to get about that many points (None: the nominal ~55k).
    n_nonfinite: append that many NaN/Inf points (label 0), as a non-dense scan would hold.
    """
    rng = np.random.default_rng(seed)
    scale = 1.0 if n_points is None else n_points / sum(p.expected_points() for p in DEMO_PRIMITIVES)
    points, labels = sample_scene(DEMO_PRIMITIVES, rng, scale, DEMO_PLACEMENT)
    if n_nonfinite:
        bad = rng.uniform(-1, 1, size=(n_nonfinite, 3)).astype(np.float32)
        bad[np.arange(n_nonfinite), rng.integers(0, 3, n_nonfinite)] = rng.choice([np.nan, np.inf, -np.inf], n_nonfinite)
        points = np.concatenate([points, bad])
        labels = np.concatenate([labels, np.zeros(n_nonfinite, np.uint32)])
    return points, labels


def write_demo_asset(path: str | Path, seed: int = 0) -> int:
    """Encode the demo room (with 150 NaN/Inf points) as a PointCloud2 file; returns its size in bytes."""
    from .cloud_file import save_pointcloud2
    from .pointcloud import encode_pointcloud2

    points, labels = make_demo_scene(seed=seed, n_nonfinite=150)
    save_pointcloud2(path, encode_pointcloud2(points, labels, frame_id=DEMO_POSE.frame_id, stamp_ns=DEMO_POSE.stamp_ns))
    return Path(path).stat().st_size


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="write the bundled demo scan")
    parser.add_argument("--write", required=True, help="output .npz path")
    args = parser.parse_args(argv)
    print(f"wrote {args.write} ({write_demo_asset(args.write) / 1e6:.2f} MB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
