"""Area-weighted surface sampling of a fixed mesh, its per-face arrays computed once.

``SurfaceSampler(mesh).sample(count, seed)`` returns exactly what ``trimesh.sample.sample_surface(mesh,
count, seed=seed)[0]`` returns (the same random draws and arithmetic), without re-deriving the face
areas, origins and edge vectors, and re-checking trimesh's cache, at every call. The scan simulation
samples every part of a layout for every record, so this is most of its time.
"""

from __future__ import annotations

import numpy as np
import trimesh


class SurfaceSampler:
    """Samples (count, 3) points on a mesh's surface; also its ``area`` and ``bounds`` (2, 3)."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.area = float(mesh.area)
        self.bounds = np.asarray(mesh.bounds)
        self._weight_cum = np.cumsum(mesh.area_faces)
        vertices, faces = np.asarray(mesh.vertices), np.asarray(mesh.faces)
        self._origins = vertices[faces[:, 0]]
        vectors = vertices[faces[:, 1:]].copy()
        vectors -= np.tile(self._origins, (1, 2)).reshape((-1, 2, 3))
        self._vectors = vectors

    def sample(self, count: int, seed: int) -> np.ndarray:
        """(count, 3) points, the same as ``trimesh.sample.sample_surface(mesh, count, seed=seed)[0]``."""
        random = np.random.default_rng(seed).random
        face_index = np.searchsorted(self._weight_cum, random(count) * self._weight_cum[-1])
        lengths = random((count, 2))  # the same draws as trimesh's (count, 2, 1)
        lengths[lengths[:, 0] + lengths[:, 1] > 1.0] -= 1.0
        np.abs(lengths, out=lengths)
        vectors = self._vectors[face_index]
        # trimesh sums the two edge terms with a reduction over an axis of 2: the same a + b, bit for bit
        return (vectors[:, 0] * lengths[:, :1] + vectors[:, 1] * lengths[:, 1:]) + self._origins[face_index]
