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
