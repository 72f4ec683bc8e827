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

from ..config import from_dict, load_yaml
from ..diffusion.config import (
    TASKS,
    DiffusionConfig,
    DiffusionModelConfig,
    ModelConfig,
    NormalizationConfig,
)


@dataclass(frozen=True)
class TrainDataConfig:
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
            raise ValueError(f"TrainDataConfig.factory must be 'module:callable', got {self.factory!r}")
        if not isinstance(self.train, dict) or not isinstance(self.val, dict):
            raise ValueError("TrainDataConfig.train and TrainDataConfig.val must be mappings of factory keyword arguments")
        if not 0.0 <= self.val_fraction < 1.0:
            raise ValueError(f"TrainDataConfig.val_fraction must be in [0, 1), got {self.val_fraction}")
        if self.num_workers < 0:
            raise ValueError(f"TrainDataConfig.num_workers must be >= 0, got {self.num_workers}")


@dataclass(frozen=True)
class TrainConfig:
    """Optimiser and loop settings (paper: Adam, lr 1e-4). ``batch_size`` is per process.

    device: "auto" (CUDA when present), "cpu" or "cuda". torch_threads: 0 keeps torch's default.
    noise_draws: (t, ε) draws per sample and step on one encoding of its scene (``DiffusionModel.loss``);
    the paper draws one. samples_seen counts samples (scenes), not draws.
    lr_warmup_steps: the learning rate rises linearly to ``lr`` over this many steps, at the start and after
    a resume from a state without optimiser moments (0: constant). lr_decay_start (0: never): from this step
    the learning rate falls along a cosine to ``lr_final`` at ``max_steps``.
    Every ``ckpt_every`` steps a checkpoint goes to ``out_dir``/checkpoints/step_NNNNNNNN (the last
    ``keep_checkpoints`` are kept); a run restarted with the same out_dir resumes from the newest.
    state_dir (empty: none): a folder, meant to be committed to git, that gets the resumable state (weights,
    EMA, step, generators; Adam's moments only if the whole stays within ``state_max_mb``) at the first
    checkpoint after every ``state_every_min`` minutes and at the end; a run resumes from whichever of it
    and the local checkpoints is newer, so the same command continues on a new machine.
    token_cache_steps (0: off, the encoder trains at every step): steps with the scene encoder frozen, on its
    tokens computed once per training sample (``token_cache.py``), after every ``encoder_train_steps``
    ordinary steps: the run cycles through encoder_train_steps + token_cache_steps steps, and the cache is
    recomputed at the first cached step after ordinary ones. One process only.
    """

    out_dir: str = "runs/default"
    max_steps: int = 20000
    batch_size: int = 32
    noise_draws: int = 1
    lr: float = 1e-4
    lr_warmup_steps: int = 0
    lr_decay_start: int = 0
    lr_final: float = 1e-5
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
    state_dir: str = ""
    state_every_min: float = 50.0
    state_max_mb: float = 15.0
    token_cache_steps: int = 0
    encoder_train_steps: int = 0

    def __post_init__(self):
        for name in ("max_steps", "batch_size", "noise_draws", "log_every", "val_every", "val_batches", "ckpt_every", "keep_checkpoints"):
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
        if self.lr_warmup_steps < 0:
            raise ValueError(f"TrainConfig.lr_warmup_steps must be >= 0, got {self.lr_warmup_steps}")
        if self.lr_decay_start < 0 or not 0 < self.lr_final <= self.lr or 0 < self.max_steps <= self.lr_decay_start:
            raise ValueError(f"TrainConfig needs 0 <= lr_decay_start < max_steps and 0 < lr_final <= lr, got "
                             f"{self.lr_decay_start}, {self.max_steps}, {self.lr_final}, {self.lr}")
        for name in ("token_cache_steps", "encoder_train_steps"):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 0:
                raise ValueError(f"TrainConfig.{name} must be an int >= 0, got {value!r}")
        if self.encoder_train_steps and not self.token_cache_steps:
            raise ValueError("TrainConfig.encoder_train_steps needs token_cache_steps > 0 (without the token cache the "
                             "encoder trains at every step)")
        if not self.state_every_min > 0 or not self.state_max_mb > 0:
            raise ValueError(f"TrainConfig needs state_every_min > 0 and state_max_mb > 0, got "
                             f"{self.state_every_min}, {self.state_max_mb}")


@dataclass(frozen=True)
class RunConfig:
    model: ModelConfig = field(default_factory=ModelConfig)
    diffusion: DiffusionConfig = field(default_factory=DiffusionConfig)
    normalization: NormalizationConfig = field(default_factory=NormalizationConfig)
    tasks: tuple[str, ...] = TASKS
    data: TrainDataConfig = field(default_factory=TrainDataConfig)
    train: TrainConfig = field(default_factory=TrainConfig)

    def __post_init__(self):
        object.__setattr__(self, "tasks", tuple(self.tasks))
        _ = self.model_config  # validates the task set

    @property
    def model_config(self) -> DiffusionModelConfig:
        return DiffusionModelConfig(self.model, self.diffusion, self.normalization, self.tasks)

    def replace_train(self, **changes) -> RunConfig:
        return dataclasses.replace(self, train=dataclasses.replace(self.train, **changes))


def _merge(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    """``over`` on top of ``base``, mapping by mapping (a value that is not a mapping replaces)."""
    out = dict(base)
    for k, v in over.items():
        out[k] = _merge(out[k], v) if isinstance(v, dict) and isinstance(out.get(k), dict) else v
    return out


def _read_run_yaml(path: Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    if path.resolve() in seen:
        raise ValueError(f"{path}: 'base' files form a cycle: {' -> '.join(str(p) for p in (*seen, path))}")
    if not path.is_file():
        raise ValueError(f"config file {path} not found")
    data = load_yaml(path)
    if isinstance(data.get("model"), str):
        ref = path.parent / data["model"]
        if not ref.is_file():
            raise ValueError(f"{path}: model file {ref} not found")
        data["model"] = load_yaml(ref).get("model", {})
    base = data.pop("base", None)
    if base is not None:
        data = _merge(_read_run_yaml(path.parent / base, (*seen, path.resolve())), data)
    return data


def load_run_config(path: str | Path) -> RunConfig:
    """Read a train_*.yaml. ``model: name.yaml`` pulls the ``model`` section of that file; ``base: other.yaml``
    (relative to this file) starts from that run config and overrides what this file gives, section by section."""
    return from_dict(RunConfig, _read_run_yaml(Path(path)))
