"""The learned grasp energy's recipe (config/grasp_energy.yaml): data, network and training."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..data.objects import CATEGORIES


@dataclass(frozen=True)
class GraspDataConfig:
    """Grasp data per object instance. Training and held-out instances come from disjoint seed
    ranges (train_seed_offset + i, heldout_seed_offset + i), so evaluation objects are never trained on.

    categories: object categories (data/objects.py). train_instances / heldout_instances: instances
    per category. stored_points: surface points kept per instance (512 are drawn per use).
    max_good: good grasps kept per instance. bad_per_instance: verified bad grasps per instance
    (half random poses near the object, half large perturbations of good grasps).
    antipodal_samples: surface samples of the antipodal search. collision_tolerance: gripper
    penetration (m) into the object that still counts as free. min_points_between: object points
    that must lie between the open fingers.
    """

    categories: tuple[str, ...] = CATEGORIES
    train_instances: int = 24
    heldout_instances: int = 4
    train_seed_offset: int = 900_000_000
    heldout_seed_offset: int = 950_000_000
    stored_points: int = 2048
    max_good: int = 300
    bad_per_instance: int = 300
    antipodal_samples: int = 500
    collision_tolerance: float = 0.002
    min_points_between: int = 3

    def __post_init__(self):
        unknown = sorted(set(self.categories) - set(CATEGORIES))
        if unknown or not self.categories:
            raise ValueError(f"GraspDataConfig.categories: unknown or empty {unknown}; known: {CATEGORIES}")
        if min(self.train_instances, self.heldout_instances, self.stored_points, self.max_good,
               self.bad_per_instance, self.antipodal_samples, self.min_points_between) < 1:
            raise ValueError(f"GraspDataConfig counts must be >= 1, got {self}")
        lo, hi = sorted((self.train_seed_offset, self.heldout_seed_offset))
        span = self.train_instances if lo == self.train_seed_offset else self.heldout_instances
        if lo + span > hi:
            raise ValueError("GraspDataConfig: training and held-out seed ranges overlap")
        if self.collision_tolerance < 0:
            raise ValueError(f"collision_tolerance must be >= 0, got {self.collision_tolerance}")


@dataclass(frozen=True)
class GraspEnergyModelConfig:
    """The energy network. points: object points encoded (object frame = their centroid, base-frame
    axes). gripper_points / region_points: query points on the open gripper's surface / in the
    closing region between the fingers. neighbours: object points pooled per query point.
    feature_dim: per-point feature width. hidden: head width. time_dim: noise-level embedding.
    translation_scale (m): one tangent unit of translation (rotation units are radians).
    sigma_min / sigma_max: the noise levels trained, in tangent units.
    """

    points: int = 512
    gripper_points: int = 24
    region_points: int = 6
    neighbours: int = 8
    feature_dim: int = 48
    hidden: int = 256
    time_dim: int = 32
    translation_scale: float = 0.1
    sigma_min: float = 0.05
    sigma_max: float = 1.0

    def __post_init__(self):
        if min(self.points, self.gripper_points, self.neighbours, self.feature_dim, self.hidden, self.time_dim) < 1:
            raise ValueError(f"GraspEnergyModelConfig sizes must be >= 1, got {self}")
        if self.region_points < 0 or self.neighbours > self.points:
            raise ValueError(f"region_points must be >= 0 and neighbours <= points, got {self}")
        if self.time_dim % 2:
            raise ValueError(f"time_dim must be even, got {self.time_dim}")
        if not 0 < self.sigma_min < self.sigma_max or self.translation_scale <= 0:
            raise ValueError(f"need 0 < sigma_min < sigma_max and translation_scale > 0, got {self}")

    def to_dict(self) -> dict:
        from dataclasses import asdict

        return asdict(self)


@dataclass(frozen=True)
class GraspTrainConfig:
    """Training. data_dir: the generated grasp data. out_dir: run folder (checkpoints, metrics).
    steps: optimiser steps (training stops earlier at max_minutes). objects_per_batch /
    grasps_per_object: batch shape. lr: Adam step. rank_weight: weight of the auxiliary ranking
    loss softplus(E(good) - E(bad)) at equal noise (0: pure denoising score matching). rank_pairs:
    "object" (pairs of the same object) or "batch" (all pairs of the batch, energies comparable across objects).
    grad_clip: gradient-norm clip. threads: torch threads. seed: RNG seed. log_every /
    eval_every: metric lines / held-out evaluation, in steps. max_minutes: wall-time budget.
    """

    data_dir: str = "data/grasp_energy"
    out_dir: str = "runs/grasp_energy"
    steps: int = 6000
    objects_per_batch: int = 8
    grasps_per_object: int = 16
    lr: float = 1e-3
    rank_weight: float = 0.3
    rank_pairs: str = "batch"
    grad_clip: float = 1.0
    threads: int = 1
    seed: int = 0
    log_every: int = 50
    eval_every: int = 250
    max_minutes: float = 22.0

    def __post_init__(self):
        if min(self.steps, self.objects_per_batch, self.grasps_per_object, self.threads, self.log_every, self.eval_every) < 1:
            raise ValueError(f"GraspTrainConfig counts must be >= 1, got {self}")
        if self.rank_pairs not in ("object", "batch"):
            raise ValueError(f"rank_pairs must be 'object' or 'batch', got {self.rank_pairs!r}")
        if self.lr <= 0 or self.rank_weight < 0 or self.grad_clip <= 0 or self.max_minutes <= 0:
            raise ValueError(f"GraspTrainConfig needs lr, grad_clip, max_minutes > 0 and rank_weight >= 0, got {self}")


@dataclass(frozen=True)
class GraspEnergyRecipe:
    """config/grasp_energy.yaml: the three sections."""

    data: GraspDataConfig = field(default_factory=GraspDataConfig)
    model: GraspEnergyModelConfig = field(default_factory=GraspEnergyModelConfig)
    train: GraspTrainConfig = field(default_factory=GraspTrainConfig)


def load_recipe(path) -> GraspEnergyRecipe:
    from ..config import load_config

    return load_config(GraspEnergyRecipe, path)
