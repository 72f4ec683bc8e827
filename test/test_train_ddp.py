"""Two-process DDP training on CPU (gloo) through torchrun: it completes and both ranks hold the same weights."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from test_train_data import FACTORY

from m2diffuser_ros.diffusion import load_checkpoint, read_metadata


@pytest.mark.slow
def test_two_process_gloo_ddp_run_agrees_on_weights(tmp_path):
    cfg = tmp_path / "train_ddp.yaml"
    cfg.write_text(f"""
model: {{num_scene_points: 256, num_task_points: 64, sa_centers: [[32, 8], [12, 4]], sa_neighbours: [8, 4],
        sa_mlps: [[16], [32]], d_model: 32, num_layers: 1, num_heads: 2, ff_mult: 2, time_dim: 32, horizon: 16}}
data: {{factory: "{FACTORY}", train: {{size: 32}}, val: {{size: 8, seed: 1}}}}
train: {{out_dir: "{tmp_path / 'run'}", max_steps: 4, batch_size: 4, log_every: 2, val_every: 4, val_batches: 1,
        ckpt_every: 2, device: cpu, progress: false, seed: 3}}
""")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")]),
           "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2",
           "-m", "m2diffuser_ros.train.cli", "--config", str(cfg)]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    check = json.loads((tmp_path / "run" / "ddp_check.json").read_text())
    assert len(check["param_sha256_per_rank"]) == 2 and check["ranks_agree"]
    meta = read_metadata(tmp_path / "run" / "final")
    assert meta["world_size"] == 2 and meta["steps"] == 4 and meta["samples_seen"] == 4 * 4 * 2
    load_checkpoint(tmp_path / "run" / "final")


# Run by the test below, as a script (``torchrun ... ddp_equal.py CONFIG`` and ``python ddp_equal.py CONFIG``): the
# trainer's CLI with DiffusionModel.loss drawing each sample's (t, ε) from a generator seeded by the sample's index,
# so that a sample's noise does not depend on its rank or its place in the batch.
EQUAL_SCRIPT = '''
import sys

import torch
from test_train_data import SyntheticTrajectories

from m2diffuser_ros.diffusion.model import DiffusionModel
from m2diffuser_ros.train import cli


class Indexed(SyntheticTrajectories):
    def __getitem__(self, index):
        return {**super().__getitem__(index), "index": torch.tensor(index)}


original = DiffusionModel.loss


def per_sample_loss(self, batch, generator=None, reduction="mean", noise_draws=1):
    parts = [original(self, {k: v[i:i + 1] for k, v in batch.items()}, torch.Generator().manual_seed(int(idx)),
                      reduction="none", noise_draws=noise_draws) for i, idx in enumerate(batch["index"])]
    loss = torch.cat(parts)
    return loss.mean() if reduction == "mean" else loss


DiffusionModel.loss = per_sample_loss
raise SystemExit(cli.main(["--config", sys.argv[1]]))
'''


@pytest.mark.slow
def test_two_gloo_processes_equal_one_process_over_the_same_global_batch(tmp_path):
    """2 ranks x 4 samples and 1 process x 8 samples, 4 steps (one epoch of 32): the same weights and EMA."""
    from m2diffuser_ros.train.state import load_state

    (tmp_path / "ddp_equal.py").write_text(EQUAL_SCRIPT)
    env = {**os.environ, "OMP_NUM_THREADS": "1",
           "PYTHONPATH": os.pathsep.join([str(tmp_path), str(Path(__file__).parent), os.environ.get("PYTHONPATH", "")])}
    runs = {}
    for name, world, batch in (("ddp", 2, 4), ("one", 1, 8)):
        cfg = tmp_path / f"{name}.yaml"
        cfg.write_text(f"""
model: {{num_scene_points: 256, num_task_points: 64, sa_centers: [[32, 8], [12, 4]], sa_neighbours: [8, 4],
        sa_mlps: [[16], [32]], d_model: 32, num_layers: 1, num_heads: 2, ff_mult: 2, time_dim: 32, horizon: 16}}
data: {{factory: "ddp_equal:Indexed", train: {{size: 32}}, val: {{size: 8, seed: 1}}}}
train: {{out_dir: "{tmp_path / name}", max_steps: 4, batch_size: {batch}, noise_draws: 2, lr: 1.0e-3, lr_warmup_steps: 2,
        log_every: 2, val_every: 4, val_batches: 1, ckpt_every: 4, device: cpu, torch_threads: 1, progress: false, seed: 3}}
""")
        launcher = ["-m", "torch.distributed.run", "--standalone", "--nproc_per_node", "2"] if world > 1 else []
        proc = subprocess.run([sys.executable, *launcher, str(tmp_path / "ddp_equal.py"), str(cfg)], env=env,
                              capture_output=True, text=True, timeout=240)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        runs[name] = load_state(tmp_path / name / "final")
    ddp, one = runs["ddp"], runs["one"]
    assert ddp.step == one.step == 4 and ddp.samples_seen == one.samples_seen == 32
    start = initial_weights(tmp_path)
    moved = max((one.model[k] - start[k]).abs().max().item() for k in start)
    assert moved > 1e-3  # the steps changed the weights: the comparison below is not of two untrained models
    for part in ("model", "ema"):
        a, b = getattr(ddp, part), getattr(one, part)
        worst = max((key_bias_free(k, a[k]) - key_bias_free(k, b[k])).abs().max().item() for k in a)
        assert worst < 1e-6, f"{part}: DDP and one process differ by up to {worst:.2e}"


def key_bias_free(name, value, d_model=32):
    """``value`` with the attention key biases zeroed: their gradient is zero in exact arithmetic (a shift shared
    by every key leaves the softmax unchanged), so Adam turns the rounding noise of a different summation order
    into steps of the learning rate's size there, and only there."""
    value = value.clone()
    if name.endswith("qkv.bias"):
        value[d_model:2 * d_model] = 0
    elif name.endswith("kv2.bias"):
        value[:d_model] = 0
    return value


def initial_weights(tmp_path):
    """The weights both runs start from (the trainer seeds torch with train.seed before building the model)."""
    import torch

    from m2diffuser_ros.diffusion.model import DiffusionModel
    from m2diffuser_ros.train.config import load_run_config

    cfg = load_run_config(tmp_path / "one.yaml")
    torch.manual_seed(cfg.train.seed)
    return DiffusionModel(cfg.model_config).state_dict()
