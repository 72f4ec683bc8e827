"""Training of the diffusion model: run config, datasets/loader glue, EMA, the loop, and the CLI."""

from .config import DataConfig, RunConfig, TrainConfig, load_run_config

__all__ = ["DataConfig", "RunConfig", "TrainConfig", "load_run_config"]
