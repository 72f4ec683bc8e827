"""Procedural household objects: 12 categories of distinct geometry, deterministic from a seed.

Every object is a list of watertight trimesh parts in its canonical frame: resting on its stable
face at z = 0, centred on the bounding-box centre in x/y. Parts may overlap (a mug's handle enters
its wall); occupancy is the union of the parts.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh
from trimesh import creation

CATEGORIES: tuple[str, ...] = (
    "box", "bottle", "can", "cup", "mug", "bowl", "plate", "pan", "utensil", "sponge", "shaker", "statue",
)
SECTIONS = 24


@dataclass(frozen=True)
class ObjectSpec:
    """One object instance: category, the seed that made it, and its parts (canonical frame)."""

    category: str
    seed: int
    parts: tuple[trimesh.Trimesh, ...]

    @cached_property
    def mesh(self) -> trimesh.Trimesh:
        """All parts as one mesh (for sampling, ray casting and rendering)."""
        return trimesh.util.concatenate(list(self.parts))

    @cached_property
    def extents(self) -> np.ndarray:
        """(3,) bounding-box size."""
        return self.mesh.extents.copy()

    @property
    def height(self) -> float:
        return float(self.extents[2])

    @property
    def footprint_radius(self) -> float:
        """Radius of the circle around the origin that holds the object's footprint."""
        return float(np.linalg.norm(self.mesh.vertices[:, :2], axis=1).max())


def _shell(profile_outer: np.ndarray, thickness: float, bottom: float) -> trimesh.Trimesh:
    """Revolve a cup-like shell: outer profile (n, 2) of (radius, z) from the bottom centre up."""
    outer = np.asarray(profile_outer, dtype=float)
    inner = outer[::-1].copy()
    inner[:, 0] = np.maximum(inner[:, 0] - thickness, 1e-3)
    inner[-1, 1] = max(inner[-1, 1], bottom)
    inner = inner[inner[:, 1] >= bottom - 1e-9]
    line = np.vstack([[0.0, 0.0], outer, inner, [0.0, bottom]])
    return creation.revolve(line, sections=SECTIONS)


def _solid(profile: np.ndarray) -> trimesh.Trimesh:
    line = np.vstack([[0.0, 0.0], np.asarray(profile, dtype=float), [0.0, float(profile[-1][1])]])
    return creation.revolve(line, sections=SECTIONS)


def _box(extents, center=(0, 0, 0), yaw: float = 0.0) -> trimesh.Trimesh:
    T = trimesh.transformations.rotation_matrix(yaw, [0, 0, 1])
    T[:3, 3] = center
    return creation.box(extents=extents, transform=T)


def _cylinder(radius: float, height: float, center=(0, 0, 0), axis=(0, 0, 1)) -> trimesh.Trimesh:
    T = trimesh.geometry.align_vectors([0, 0, 1], axis)
    T[:3, 3] = center
    return creation.cylinder(radius=radius, height=height, sections=SECTIONS, transform=T)


def make_box(r: np.random.Generator) -> list[trimesh.Trimesh]:
    e = [r.uniform(0.045, 0.07), r.uniform(0.08, 0.16), r.uniform(0.08, 0.2)]
    return [_box(e, (0, 0, e[2] / 2))]


def make_bottle(r):
    rb, h = r.uniform(0.028, 0.036), r.uniform(0.2, 0.27)
    rn = r.uniform(0.011, 0.015)
    body = 0.6 * h
    return [_solid([[rb, 0.0], [rb, body], [rn, body + 0.06 * h / 0.25], [rn, h]])]


def make_can(r):
    rad, h = r.uniform(0.03, 0.035), r.uniform(0.1, 0.13)
    return [_cylinder(rad, h, (0, 0, h / 2))]


def make_cup(r):
    rb, rt, h = r.uniform(0.025, 0.03), r.uniform(0.033, 0.037), r.uniform(0.08, 0.11)
    return [_shell([[rb, 0.0], [rt, h]], 0.005, 0.006)]


def make_mug(r):
    rad, h = r.uniform(0.03, 0.036), r.uniform(0.08, 0.1)
    cup = _shell([[rad, 0.0], [rad, h]], 0.005, 0.006)
    major, minor = r.uniform(0.022, 0.028), 0.006
    handle = creation.torus(major_radius=major, minor_radius=minor, major_sections=SECTIONS, minor_sections=8)
    T = trimesh.transformations.rotation_matrix(np.pi / 2, [1, 0, 0])
    T[:3, 3] = [rad + major * 0.55, 0.0, h / 2]
    handle.apply_transform(T)
    return [cup, handle]


def make_bowl(r):
    rb, rt, h = r.uniform(0.035, 0.045), r.uniform(0.07, 0.09), r.uniform(0.05, 0.07)
    return [_shell([[rb, 0.0], [rb + 0.6 * (rt - rb), 0.6 * h], [rt, h]], 0.006, 0.008)]


def make_plate(r):
    rt, h = r.uniform(0.09, 0.12), r.uniform(0.03, 0.036)
    return [_shell([[rt * 0.8, 0.0], [rt, 0.01], [rt, h]], 0.006, 0.006)]


def make_pan(r):
    rad, h = r.uniform(0.085, 0.105), r.uniform(0.04, 0.05)
    body = _shell([[rad, 0.0], [rad, h]], 0.004, 0.005)
    length = r.uniform(0.14, 0.18)
    handle = _box([length, 0.022, 0.016], (rad + length / 2 - 0.005, 0.0, h - 0.012))
    return [body, handle]


def make_utensil(r):
    length, width, thick = r.uniform(0.2, 0.28), r.uniform(0.022, 0.032), r.uniform(0.022, 0.03)
    head = _box([0.07, width + 0.025, thick * 0.7], (length / 2 - 0.035, 0.0, thick * 0.35))
    return [_box([length, width, thick], (0, 0, thick / 2)), head]


def make_sponge(r):
    e = [r.uniform(0.09, 0.12), r.uniform(0.055, 0.07), r.uniform(0.03, 0.045)]
    return [_box(e, (0, 0, e[2] / 2))]


def make_shaker(r):
    rad, h = r.uniform(0.019, 0.025), r.uniform(0.075, 0.1)
    body = _cylinder(rad, h, (0, 0, h / 2))
    cap = creation.icosphere(subdivisions=2, radius=rad * 0.95)
    cap.apply_translation([0, 0, h])
    return [body, cap]


def make_statue(r):
    """Irregular stack: a plinth, a tilted body and a head, each of random primitive kind."""
    base_h, w = r.uniform(0.02, 0.035), r.uniform(0.06, 0.08)
    parts = [_box([w, w, base_h], (0, 0, base_h / 2), yaw=r.uniform(0, np.pi))]
    z = base_h
    for _ in range(int(r.integers(2, 4))):
        kind, s = r.integers(3), r.uniform(0.022, 0.034)
        off = r.uniform(-0.012, 0.012, 2)
        if kind == 0:
            hh = r.uniform(0.04, 0.07)
            parts.append(_box([s * 1.6, s * 1.2, hh], (off[0], off[1], z + hh / 2), yaw=r.uniform(0, np.pi)))
            z += hh * 0.9
        elif kind == 1:
            sph = creation.icosphere(subdivisions=2, radius=s)
            sph.apply_translation([off[0], off[1], z + s * 0.9])
            parts.append(sph)
            z += 1.7 * s
        else:
            hh = r.uniform(0.03, 0.06)
            cap = creation.capsule(height=hh, radius=s * 0.8, count=[12, 8])
            cap.apply_translation([off[0], off[1], z + hh / 2 + s * 0.8])
            parts.append(cap)
            z += hh + 1.4 * s
    return parts


_FACTORIES = {
    "box": make_box, "bottle": make_bottle, "can": make_can, "cup": make_cup, "mug": make_mug,
    "bowl": make_bowl, "plate": make_plate, "pan": make_pan, "utensil": make_utensil,
    "sponge": make_sponge, "shaker": make_shaker, "statue": make_statue,
}


def make_object(category: str, seed: int) -> ObjectSpec:
    """Build one object of ``category`` deterministically from ``seed``, canonicalised."""
    if category not in _FACTORIES:
        raise ValueError(f"unknown object category {category!r}; known: {', '.join(CATEGORIES)}")
    parts = _FACTORIES[category](np.random.default_rng([seed, CATEGORIES.index(category)]))
    lo, hi = trimesh.util.concatenate(parts).bounds
    shift = np.array([-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2]])
    for p in parts:
        p.apply_translation(shift)
    return ObjectSpec(category, int(seed), tuple(parts))
