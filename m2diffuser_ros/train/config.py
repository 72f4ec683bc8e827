"""Training run config: the model bundle (network, schedule, normalisation, tasks) + data + optimiser.

A ``config/train_*.yaml`` has sections ``model`` (a mapping, or the name of a YAML file in the same
folder whose ``model`` section is used, e.g. ``model_default.yaml``), ``diffusion``,
``normalization``, ``tasks``, ``data`` and ``train``; missing sections take the defaults.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m2diffuser_ros.config import from_dict, load_yaml
from m2diffuser_ros.diffusion.config import (
    TASKS,
    DiffusionConfig,
    DiffusionModelConfig,
    ModelConfig,
    NormalizationConfig,
)


@dataclass(frozen=True)
class DataConfig:
    """Where samples come from: ``factory`` ("module:callable") is called as factory(**train) and
    factory(**val); each returns a torch Dataset of dicts (points, segments, trajectory, task).
    With ``val`` empty, ``val_fraction`` of the training set (a seeded random subset) is held out.
    ``cache_grouping`` keeps each sample's FPS/kNN grouping (int16) after its first use; ``grouping_cache_dir``
    (empty: none) also keeps it on disk, keyed by the sample's points, so resumed runs skip it.
    """

    factory: str = "m2diffuser_ros.data.dataset:DemonstrationDataset"
    train: dict[str, Any] = field(default_factory=dict)
    val: dict[str, Any] = field(default_factory=dict)
    val_fraction: float = 0.05
    cache_grouping: bool = True
    grouping_cache_dir: str = ""
    num_workers: int = 0

    def __post_init__(self):
        if ":" not in self.factory:
            raise ValueError(f"DataConfig.factory must be 'module:callable', got {self.factory!r}")
        if not isinstance(self.train, dict) or not isinstance(self.val, dict):
            raise ValueError("DataConfig.train and DataConfig.val must be mappings of factory keyword arguments")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"DataConfig.val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.num_workers < 0:
            raise ValueError(f"DataConfig.num_workers must be >= 0, got {self.num_workers}")


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser and loop settings (paper: Adam, lr 1e-4). ``batch_size`` is per process.

    device: "auto" (CUDA when present), "cpu" or "cuda". torch_threads: 0 keeps torch's default.
    Every ``ckpt_every`` steps a checkpoint goes to ``out_dir``/checkpoints/step_NNNNNNNN (the last
    ``keep_checkpoints`` are kept); a run restarted with the same out_dir resumes from the newest.
    """

    out_dir: str = "runs/default"
    max_steps: int = 20000
    batch_size: int = 32
    lr: float = 1e-4
    weight_decay: float = 0.0
    grad_clip: float = 1.0
    ema_decay: float = 0.999
    log_every: int = 50
    val_every: int = 500
    val_batches: int = 8
    ckpt_every: int = 500
    keep_checkpoints: int = 3
    seed: int = 0
    device: str = "auto"
    torch_threads: int = 0
    progress: bool = True

    def __post_init__(self):
        for name in ("max_steps", "batch_size", "log_every", "val_every", "val_batches", "ckpt_every", "keep_checkpoints"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"TrainConfig.{name} must be a positive int, got {value!r}")
        if not self.lr > 0:
            raise ValueError(f"TrainConfig.lr must be > 0, got {self.lr}")
        if self.weight_decay < 0 or not self.grad_clip > 0:
            raise ValueError(f"TrainConfig needs weight_decay >= 0 and grad_clip > 0, got {self.weight_decay}, {self.grad_clip}")
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"TrainConfig.ema_decay must be in [0, 1), got {self.ema_decay}")
        if self.device not in ("auto", "cpu", "cuda"):
            raise ValueError(f"TrainConfig.device must be 'auto', 'cpu' or 'cuda', got {self.device!r}")
        if self.torch_threads < 0:
            raise ValueError(f"TrainConfig.torch_threads must be >= 0, got {self.torch_threads}")


@dataclass(frozen=True)
class RunConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    normalization: NormalizationConfig = field(default_factory=NormalizationConfig)
    tasks: tuple[str, ...] = TASKS
    data: DataConfig = field(default_factory=DataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self):
        object.__setattr__(self, "tasks", tuple(self.tasks))
        _ = self.model_config  # validates the task set

    @property
    def model_config(self) -> DiffusionModelConfig:
        return DiffusionModelConfig(self.model, self.diffusion, self.normalization, self.tasks)

    def replace_train(self, **changes) -> RunConfig:
        return dataclasses.replace(self, train=dataclasses.replace(self.train, **changes))


def load_run_config(path: str | Path) -> RunConfig:
    """Read a train_*.yaml; ``model: name.yaml`` pulls the ``model`` section of that sibling file."""
    path = Path(path)
    data = load_yaml(path)
    if isinstance(data.get("model"), str):
        ref = path.parent / data["model"]
        if not ref.is_file():
            raise ValueError(f"{path}: model file {ref} not found")
        data["model"] = load_yaml(ref).get("model", {})
    return from_dict(RunConfig, data)
