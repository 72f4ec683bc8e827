"""Grasp-energy checkpoints: the diffusion checkpoints' folder format and mismatch errors.

    <dir>/model.safetensors   weights (the gripper query points included); the header repeats the config
    <dir>/config.yaml         format, version, model (GraspEnergyModelConfig)
    <dir>/metadata.json       data hash and sizes, steps, wall time, losses, held-out figures, git commit
"""

from __future__ import annotations

import json
from dataclasses import fields
from functools import lru_cache
from pathlib import Path
from typing import Any

import torch
import yaml
from safetensors.torch import load_file, safe_open, save_file

from ..config import from_dict
from ..diffusion.checkpoint import CheckpointMismatchError, config_diff
from .config import GraspEnergyModelConfig
from .model import GraspEnergyNetwork

FORMAT = "m2diffuser-grasp-energy"
VERSION = 1
WEIGHTS, CONFIG, METADATA = "model.safetensors", "config.yaml", "metadata.json"
MAX_BYTES = 10 * 1024 * 1024


def save_grasp_energy(path: str | Path, net: GraspEnergyNetwork, metadata: dict[str, Any] | None = None) -> Path:
    path = Path(path)
    path.mkdir(parents=True, exist_ok=True)
    config = {"format": FORMAT, "version": VERSION, "model": net.config.to_dict()}
    weights = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    save_file(weights, str(path / WEIGHTS), metadata={"format": FORMAT, "config": json.dumps(config, sort_keys=True)})
    (path / CONFIG).write_text(yaml.safe_dump(config, sort_keys=False))
    (path / METADATA).write_text(json.dumps(metadata or {}, indent=2, sort_keys=True) + "\n")
    return path


def load_grasp_energy(path: str | Path, device: str | torch.device = "cpu",
                      expect: GraspEnergyModelConfig | None = None) -> GraspEnergyNetwork:
    """The network of ``path`` in eval mode; CheckpointMismatchError names what does not fit."""
    path = Path(path)
    for name in (CONFIG, WEIGHTS):
        if not (path / name).is_file():
            raise FileNotFoundError(f"grasp-energy checkpoint {path}: missing {name}")
    data = yaml.safe_load((path / CONFIG).read_text()) or {}
    if data.get("format") != FORMAT or data.get("version") != VERSION:
        raise CheckpointMismatchError(path, f"not a {FORMAT} v{VERSION} config",
                                      [f"format={data.get('format')!r}", f"version={data.get('version')!r}"])
    model = data.get("model") or {}
    known = {f.name for f in fields(GraspEnergyModelConfig)}
    if set(model) - known:
        raise CheckpointMismatchError(path, "config keys unknown to this code", sorted(f"model.{k}" for k in set(model) - known))
    if known - set(model):
        raise CheckpointMismatchError(path, "config keys this code needs are missing", sorted(f"model.{k}" for k in known - set(model)))
    config = from_dict(GraspEnergyModelConfig, model)
    with safe_open(str(path / WEIGHTS), framework="pt") as f:
        stored = json.loads((f.metadata() or {}).get("config", "{}"))
    diff = config_diff(data, stored) if stored else []
    if diff:
        raise CheckpointMismatchError(path, f"{CONFIG} differs from the config stored with the weights", diff)
    if expect is not None:
        diff = config_diff(config.to_dict(), expect.to_dict())
        if diff:
            raise CheckpointMismatchError(path, "config differs from the expected one (checkpoint vs expected)", diff)
    weights = load_file(str(path / WEIGHTS))
    if "query" not in weights:
        raise CheckpointMismatchError(path, "weights lack the gripper query points", ["query"])
    net = GraspEnergyNetwork(config, weights["query"].numpy())
    own = net.state_dict()
    bad = sorted(set(own) ^ set(weights))
    bad += [f"{k} {tuple(weights[k].shape)} vs {tuple(own[k].shape)}" for k in sorted(set(own) & set(weights))
            if weights[k].shape != own[k].shape]
    if bad:
        raise CheckpointMismatchError(path, "weights do not fit the network built from the config", bad)
    net.load_state_dict(weights)
    for p in net.parameters():
        p.requires_grad_(False)
    return net.to(device).eval()


@lru_cache(maxsize=4)
def cached_grasp_energy(path: str) -> GraspEnergyNetwork:
    """Load once per process (the guidance term calls this at every step)."""
    return load_grasp_energy(path)


def resolve_checkpoint(path: str) -> Path:
    """The first of planner.defaults.checkpoint_candidates (as given or from the working directory,
    the repository root, share/m2diffuser_ros of a colcon install) that exists; else the repository
    path, for the loader's error message."""
    from ..planner.defaults import REPO_ROOT, checkpoint_candidates

    return next((p for p in checkpoint_candidates(path) if p.exists()), REPO_ROOT / path)
