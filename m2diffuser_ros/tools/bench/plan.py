"""``m2diffuser-bench plan``: median seconds of a full guided plan (config/planner.yaml: its candidates
and denoising steps with the guidance at every step, the refinement, then the polish) on the bundled
scene, and in the same run of the unguided sampler (no guidance, no polish) and of the guided sampler
without the polish, with the ratio full plan / sampler.
The three variants are warmed up, then timed in turn within each repeat."""

from __future__ import annotations

import statistics
import time
from dataclasses import replace

import torch

from m2diffuser_ros.planner.bundled import goal_problem
from m2diffuser_ros.planner.defaults import default_planner_config
from m2diffuser_ros.planner.motion_planner import MotionPlanner
from m2diffuser_ros.resources import DEFAULT_CHECKPOINT, resolve_checkpoint
from m2diffuser_ros.robot import RobotModel, home_configuration


def run(args) -> dict:
    robot = RobotModel()
    config = replace(default_planner_config(), device=args.device)
    if args.threads:
        config = replace(config, threads=args.threads)  # the planner sets torch's threads from its config
    planner = MotionPlanner.from_checkpoint(resolve_checkpoint(getattr(args, "checkpoint", None) or DEFAULT_CHECKPOINT),
                                            config, robot)
    task, obs = goal_problem(robot)
    q0 = home_configuration().numpy()
    repeats = max(1, min(args.repeats, 10))
    out = {"benchmark": "plan", "device": args.device, "threads": torch.get_num_threads(), "candidates": config.num_candidates,
           "refine_steps": config.guidance.refine_steps, "repeats": repeats}
    sampler_only = dict(route=replace(config.route, enabled=False),  # the sampler alone: no route, no plan B
                        fallback=replace(config.fallback, repair=False, rrt=False))
    variants = {"unguided": replace(config, method="unguided", polish=replace(config.polish, enabled=False), **sampler_only),
                "guided_raw": replace(config, polish=replace(config.polish, enabled=False), **sampler_only),
                "guided": config}
    planners = {method: MotionPlanner(planner.model, robot, variant) for method, variant in variants.items()}
    for p in planners.values():
        p.plan(task, obs, q0, seed=0)  # warm-up
    runs = {method: [] for method in planners}
    for k in range(repeats):  # variants interleaved, so a change of the machine's speed hits them alike
        for method, p in planners.items():
            t0 = time.perf_counter()
            result = p.plan(task, obs, q0, seed=k)
            runs[method].append((time.perf_counter() - t0, result.timings, result.num_valid))
    for method, rows in runs.items():
        times, phases, valid = zip(*rows)
        out[f"median_{method}_s"] = round(statistics.median(times), 4)
        out[f"{method}_phases_s"] = {k: round(statistics.median(ph[k] for ph in phases), 4) for k in phases[0]}
        out[f"{method}_mean_valid_candidates"] = round(statistics.mean(valid), 2)
        out[f"{method}_success_rate"] = round(sum(v > 0 for v in valid) / len(valid), 3)
    out["guided_over_unguided"] = round(out["median_guided_s"] / out["median_unguided_s"], 3)
    out["target_guided_s"] = 0.5  # the latency goal: a plan in half a second at <= 2x the unguided sampler
    out["target_ratio"] = 2.0
    return out
