"""Quality of unguided samples on a test set: final tool position error and collision rate, per task.

    python -m m2diffuser_ros.diffusion.quality --checkpoint models/m2diffuser_cpu \
        --config config/train_default.yaml --kwargs '{"paths": "data/test1"}' --limit 200 --out quality.json

Samples come from the data factory of a train config (``data.factory``) called with ``--kwargs``.
For each sample the model samples ``--candidates`` trajectories without guidance; every candidate
counts (no selection). Metrics (the benchmark issue turns them into a table):

- final TCP position / orientation error against the sample's ``goal_pose`` (goal reaching: the
  expert's final TCP pose, where the goal points are rendered; grasping: the grasp the expert chose,
  one of many valid ones, so only indicative), else the expert's final TCP pose; median over
  goal-reaching candidates: target <= 10 cm;
- collision: a waypoint collides when a robot collision sphere penetrates the scene deeper than
  ``--tolerance`` according to the SDF that ``SceneSDF.from_points`` builds from the sample's 4096
  scene points (an approximation of the true scene; the evaluation issue has the exact check);
  a trajectory collides when any waypoint does. Paper "w/o opt." rows: 34 % grasp, 42 % place,
  27 % goal;
- joint-limit violations (any waypoint outside the limits) and step-limit violations.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path

import numpy as np
import torch

from ..data.validate import rotation_error_deg
from .checkpoint import load_checkpoint
from .config import TASKS
from .model import DiffusionModel

PAPER_WO_OPT_COLLISION = {"grasp": 0.34, "place": 0.42, "goal": 0.27}


def evaluate_sample(model: DiffusionModel, robot, sample: dict, candidates: int, seed: int, tolerance: float) -> list[dict]:
    """Metrics of each unguided candidate for one dataset sample."""
    from m2diffuser_ros.scene.labels import SEGMENT_SCENE
    from m2diffuser_ros.scene.sdf import SceneSDF

    points, segments, expert = sample["points"], sample["segments"], sample["trajectory"].double()
    scene = model.encode_scene(points, segments)
    traj = model.sample(scene, expert[0].float(), candidates, generator=torch.Generator().manual_seed(seed))[0].double()
    goal = sample["goal_pose"].double() if "goal_pose" in sample else robot.tcp_pose(expert[-1])
    final = robot.tcp_pose(traj[:, -1])
    pos_err = (final[:, :3, 3] - goal[:3, 3]).norm(dim=-1)
    rot_err = rotation_error_deg(final[:, :3, :3], goal[:3, :3])
    sdf = SceneSDF.from_points(points[segments == SEGMENT_SCENE].numpy())
    centres = robot.sphere_centres(traj)  # (C, H, S, 3)
    depth = robot.sphere_radii(torch.float64) - sdf.query(centres.double())
    collides = (depth > tolerance).flatten(1).any(-1)
    limits = robot.joint_limits(torch.float64)
    out_of_limits = ((traj < limits[:, 0]) | (traj > limits[:, 1])).flatten(1).any(-1)
    step_violation = ((traj[:, 1:] - traj[:, :-1]).abs() > robot.step_limits(torch.float64) + 1e-6).flatten(1).any(-1)
    task = TASKS[int(sample["task"])]
    return [{"task": task, "final_position_error_m": float(pos_err[c]), "final_rotation_error_deg": float(rot_err[c]),
             "collision": bool(collides[c]), "joint_limit_violation": bool(out_of_limits[c]),
             "step_limit_violation": bool(step_violation[c])} for c in range(candidates)]


def summarize(rows: list[dict]) -> dict:
    summary = {}
    for task in TASKS:
        r = [x for x in rows if x["task"] == task]
        if not r:
            continue
        summary[task] = {
            "trajectories": len(r),
            "median_final_position_error_m": statistics.median(x["final_position_error_m"] for x in r),
            "median_final_rotation_error_deg": statistics.median(x["final_rotation_error_deg"] for x in r),
            "collision_rate": float(np.mean([x["collision"] for x in r])),
            "paper_wo_opt_collision_rate": PAPER_WO_OPT_COLLISION[task],
            "joint_limit_violation_rate": float(np.mean([x["joint_limit_violation"] for x in r])),
            "step_limit_violation_rate": float(np.mean([x["step_limit_violation"] for x in r])),
        }
    if "goal" in summary:
        summary["goal"]["meets_position_target_0.10m"] = summary["goal"]["median_final_position_error_m"] <= 0.10
    return summary


def main(argv: list[str] | None = None) -> int:
    from m2diffuser_ros.robot import RobotModel
    from m2diffuser_ros.train.config import load_run_config
    from m2diffuser_ros.train.data import import_object

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--checkpoint", type=Path, required=True)
    parser.add_argument("--config", type=Path, required=True, help="train yaml whose data.factory builds the test set")
    parser.add_argument("--kwargs", default="{}", help="JSON keyword arguments for the factory (the test split)")
    parser.add_argument("--limit", type=int, default=0, help="evaluate N samples spread evenly over the set (0: all)")
    parser.add_argument("--candidates", type=int, default=1)
    parser.add_argument("--tolerance", type=float, default=0.01, help="penetration depth (m) that counts as collision")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path)
    args = parser.parse_args(argv)

    model = load_checkpoint(args.checkpoint)
    dataset = import_object(load_run_config(args.config).data.factory)(**json.loads(args.kwargs))
    robot = RobotModel()
    n = len(dataset) if not args.limit else min(args.limit, len(dataset))
    indices = np.linspace(0, len(dataset) - 1, n).round().astype(int).tolist() if n else []
    rows, start = [], time.perf_counter()
    for i in indices:
        rows += evaluate_sample(model, robot, dataset[i], args.candidates, args.seed + i, args.tolerance)
    result = {"checkpoint": str(args.checkpoint), "dataset_size": len(dataset), "samples": n, "candidates": args.candidates, "guidance": None,
              "seconds": round(time.perf_counter() - start, 1), "per_task": summarize(rows)}
    if args.out:
        args.out.write_text(json.dumps({**result, "rows": rows}, indent=2) + "\n")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
