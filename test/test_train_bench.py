"""``m2diffuser-bench train_step``: the phased step computes the trainer's loss and the JSON has every phase."""

from __future__ import annotations

import json

from test_train_data import FACTORY


def test_train_step_benchmark_reports_phases_and_rates(tmp_path, capsys):
    from m2diffuser_ros.tools.bench import BENCHMARKS, main

    assert BENCHMARKS["train_step"] == "m2diffuser_ros.tools.bench.train_step"
    cfg = tmp_path / "train_tiny.yaml"
    cfg.write_text(f"""
model: {{num_scene_points: 256, num_task_points: 64, sa_centers: [[32, 8], [12, 4]], sa_neighbours: [8, 4],
        sa_mlps: [[16], [32]], d_model: 32, num_layers: 1, num_heads: 2, ff_mult: 2, time_dim: 32, horizon: 16}}
data: {{factory: "{FACTORY}", train: {{size: 40}}, val: {{size: 8, seed: 1}}}}
train: {{out_dir: "{tmp_path / 'run'}", batch_size: 4, noise_draws: 2, device: cpu, torch_threads: 1,
        token_cache_steps: 30, encoder_train_steps: 10}}
""")
    assert main(["train_step", "--config", str(cfg), "--repeats", "3"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["benchmark"] == "train_step" and result["batch_size"] == 4 and result["threads"] == 1
    assert set(result["phases"]) == {"data", "encoder_fwd", "denoiser_fwd", "denoiser_bwd", "encoder_bwd", "optimiser"}
    assert all(p["min_ms"] > 0 and p["median_ms"] >= p["min_ms"] for p in result["phases"].values())
    assert result["max_loss_diff"] < 1e-6 and result["train_samples"] == 40 and result["samples_per_s"] > 0
    assert result["cached_step_median_ms"] > 0 and result["refresh_ms_per_sample"] > 0
    assert result["cycle_samples_per_s"] > 0 and result["cycle_samples_per_cpu_s"] > 0 and result["frozen_encoder_samples_per_s"] > 0
    assert not (tmp_path / "run").exists()  # the benchmark writes into a temporary folder only
