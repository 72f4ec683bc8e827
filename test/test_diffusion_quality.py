"""The unguided-quality script's metrics, and the sampler benchmark's output."""

from __future__ import annotations

import json
import types

import pytest
import torch
from test_train_data import TINY, SyntheticTrajectories

from m2diffuser_ros.diffusion import DiffusionModel
from m2diffuser_ros.diffusion.quality import evaluate_sample, summarize


def _sample(scene_points):
    s = SyntheticTrajectories(1)[0]
    s["points"][:256] = scene_points
    return s


def test_collision_check_sees_a_scene_that_surrounds_the_start(robot):
    torch.manual_seed(0)
    model = DiffusionModel(TINY)
    g = torch.Generator().manual_seed(0)
    around_base = torch.rand(256, 3, generator=g) * torch.tensor([0.6, 0.5, 0.3]) - torch.tensor([0.3, 0.25, 0.0])
    far_away = around_base + torch.tensor([30.0, 0.0, 0.0])
    hit = evaluate_sample(model, robot, _sample(around_base), candidates=2, seed=0, tolerance=0.01)
    free = evaluate_sample(model, robot, _sample(far_away), candidates=2, seed=0, tolerance=0.01)
    assert all(r["collision"] for r in hit) and not any(r["collision"] for r in free)
    assert all(r["final_position_error_m"] >= 0 and 0 <= r["final_rotation_error_deg"] <= 180 for r in hit)


def test_summary_per_task():
    rows = [{"task": "goal", "final_position_error_m": e, "final_rotation_error_deg": 5.0, "collision": c,
             "joint_limit_violation": False, "step_limit_violation": False} for e, c in ((0.05, True), (0.2, False), (0.08, False))]
    s = summarize(rows)
    assert s["goal"]["median_final_position_error_m"] == 0.08 and s["goal"]["collision_rate"] == pytest.approx(1 / 3)
    assert s["goal"]["meets_position_target_0.10m"] and "grasp" not in s


def test_sampler_benchmark_reports_json(capsys, monkeypatch):
    """The CLI wiring and JSON line, on the tiny network (the real figure is in docs/notes/issue-5.md)."""
    from m2diffuser_ros.cli.bench import main
    from m2diffuser_ros.diffusion import bench

    monkeypatch.setattr(bench, "load_default_model", lambda device="cpu": (DiffusionModel(TINY).eval(), "tiny"))
    assert main(["sampler", "--repeats", "1"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["benchmark"] == "sampler" and result["candidates"] == 8 and result["diffusion_steps"] == 50
    assert result["median_ms"] > 0 and result["target_ms"] == 500.0


def test_bench_scene_contract():
    from m2diffuser_ros.diffusion.bench import bench_scene

    points, segments, q0 = bench_scene(types.SimpleNamespace(model=TINY.model))
    assert points.shape == (320, 3) and segments.shape == (320,) and int(segments[-1]) == 3 and q0.shape == (10,)
