"""Demo step: fresh (unseen-family) layouts, grasp tasks planned by the expert until it solves one, rendered."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from m2diffuser_ros.data.config import load_data_config
from m2diffuser_ros.data.expert import Expert
from m2diffuser_ros.data.layouts import UNSEEN_SEED_OFFSET, generate_layout
from m2diffuser_ros.data.problems import ProblemSampler
from m2diffuser_ros.data.render import render_sample
from m2diffuser_ros.data.scan import model_input, simulate_scan
from m2diffuser_ros.data.voxels import LayoutGeometry
from m2diffuser_ros.robot.model import RobotModel

LAYOUTS = 4


def _layout_and_expert(cfg, robot, seed: int):
    """A layout, its first grasp tasks and the expert's results on them (pairs until one is solved)."""
    t0 = time.perf_counter()
    layout = generate_layout(seed)
    geo = LayoutGeometry.build(layout, cfg.layouts.sdf_pitch, cfg.layouts.sdf_z_max)
    print(f"layout {layout.layout_id}: room {layout.room[0]:.1f} x {layout.room[1]:.1f} m, {len(layout.furniture)} "
          f"furniture, {len(layout.supports)} supports, {len(layout.objects)} objects; SDF {geo.frame.shape} at "
          f"{geo.frame.pitch * 100:g} cm ({time.perf_counter() - t0:.1f} s)")
    sampler = ProblemSampler(robot, geo, cfg.tasks)
    candidates = [p for p in (sampler.grasp(k) for k in range(12)) if not isinstance(p, str)]
    expert, problems, results = Expert(robot, cfg.expert, seed=0), [], []
    t1 = time.perf_counter()
    for start in range(0, min(len(candidates), 6), 2):
        batch = candidates[start:start + 2]
        problems += batch
        results += expert.solve(batch, cfg.tasks.approach_distance)
        if any(r.ok for r in results):
            break
    print(f"expert: {len(problems)} grasp tasks in {time.perf_counter() - t1:.1f} s -> "
          + ", ".join(f"{p.params['object_id']}: {r.reason}" for p, r in zip(problems, results)))
    return layout, problems, results


def demo_step(ctx: dict) -> None:
    cfg = load_data_config()
    robot = ctx.get("robot") or RobotModel()
    for attempt in range(LAYOUTS):  # fresh layouts until the expert solves a task in one (it solves about half)
        seed = UNSEEN_SEED_OFFSET + 500 + int(ctx.get("seed", 0)) + attempt  # outside every dataset's layout range
        layout, problems, results = _layout_and_expert(cfg, robot, seed)
        if any(r.ok for r in results):
            break
    ok = [i for i, r in enumerate(results) if r.ok] or [int(np.argmax([r.validation.min_clearance for r in results]))]
    p, r = problems[ok[0]], results[ok[0]]
    v = r.validation
    print(f"  shown: {p.params['object_id']} from {np.linalg.norm(r.trajectory[-1, :2]):.2f} m base travel; "
          f"clearance {v.min_clearance * 100:.1f} cm, goal error {v.goal_position_error * 1000:.1f} mm / "
          f"{v.goal_rotation_error_deg:.2f} deg ({r.reason})")
    pw, lab = simulate_scan(layout, p.start, cfg.scan, p.task_seed, target_object=p.params["object_id"])
    pts, seg = model_input(pw, lab, p.start, 1, p.task_seed)
    out = render_sample(pts, seg, r.trajectory, Path("runs") / "demo" / "data_expert.png", robot,
                        f"expert grasp of {p.params['object_id']} in {layout.layout_id}")
    print(f"  scan {len(pw)} points -> model input {pts.shape}; picture {out}")
    ctx["layout"], ctx["expert_trajectory"] = layout, r.trajectory
