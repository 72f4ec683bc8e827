"""The M2Diffuser trajectory prior: ε-network, DDPM schedule, normalisation, sampler, checkpoints (pure PyTorch).

    model = load_checkpoint("models/m2diffuser_cpu")            # or DiffusionModel(DiffusionModelConfig())
    scene = model.encode_scene(points, segments)               # once per plan: (N, 3), (N,) or batched
    trajs = model.sample(scene, q0, 8, generator=g, guidance=hook)   # (S, 8, 50, 10), joint units

A guidance hook is ``hook(mean, variance, t, context) -> mean`` (see ``sampler``).
"""

from .checkpoint import CheckpointMismatchError, load_checkpoint, read_metadata, save_checkpoint
from .config import (
    TASKS,
    DiffusionConfig,
    DiffusionModelConfig,
    ModelConfig,
    NormalizationConfig,
    cpu_preset,
    gpu_preset,
)
from .encoder import compute_grouping
from .model import DiffusionModel
from .network import EpsilonNetwork, SceneEncoding, count_parameters
from .sampler import GuidanceHook, StepContext, sample
from .schedule import DDPMSchedule, JointNormalizer

__all__ = [
    "TASKS", "CheckpointMismatchError", "DDPMSchedule", "DiffusionConfig", "DiffusionModel", "DiffusionModelConfig",
    "EpsilonNetwork", "GuidanceHook", "JointNormalizer", "ModelConfig", "NormalizationConfig", "SceneEncoding",
    "StepContext", "compute_grouping", "count_parameters", "cpu_preset", "gpu_preset", "load_checkpoint",
    "read_metadata", "sample", "save_checkpoint",
]
