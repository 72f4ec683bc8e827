"""Defaults shared by the CLIs, the benchmarks and the ROS node: where the shipped model and the
planner config are found (source tree, working directory, or share/m2diffuser_ros after colcon)."""

from __future__ import annotations

import os
from pathlib import Path

from ..config import config_dir, load_config
from .motion_planner import PlannerConfig

REPO_ROOT = Path(__file__).resolve().parents[2]
DEFAULT_CHECKPOINT = "models/m2diffuser_cpu"


def checkpoint_candidates(value: str) -> list[Path]:
    """Where a checkpoint is looked for: as given (absolute or from the working directory), then
    the source tree, then share/m2diffuser_ros of a colcon install."""
    path = Path(os.path.expanduser(value))
    if path.is_absolute():
        return [path]
    out = [Path.cwd() / path, REPO_ROOT / path]
    try:
        from ..ament import package_share

        out.append(package_share() / path)
    except (LookupError, ImportError, OSError):  # not a colcon install (or no AMENT_PREFIX_PATH)
        pass
    return list(dict.fromkeys(out))


def resolve_checkpoint(value: str = DEFAULT_CHECKPOINT) -> Path:
    """The checkpoint folder named by ``value``; FileNotFoundError lists where it was looked for."""
    candidates = checkpoint_candidates(value)
    for path in candidates:
        if path.is_dir():
            return path
    looked = ", ".join(str(p) for p in candidates)
    raise FileNotFoundError(f"checkpoint {value!r} not found (looked in {looked}); models/README.md says how to "
                            "train one")


def default_planner_config() -> PlannerConfig:
    """PlannerConfig of config/planner.yaml (dataclass defaults if the file is absent)."""
    path = config_dir() / "planner.yaml"
    return load_config(PlannerConfig, path) if path.is_file() else PlannerConfig()
