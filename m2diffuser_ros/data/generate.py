"""Dataset generation: work units -> problems -> expert -> validated records, sharded and resumable.

A work unit is (split, task, layout seed, chunk): ``tasks_per_unit`` task seeds in one layout, so
the layout's privileged SDF is built once per unit. Units are enumerated deterministically (layouts
round-robin, then chunks); ``--shard I/N`` keeps units u with u % N == I, so N machines generate
disjoint units under any scheduler and their directories merge by copying. A unit whose file exists
is skipped (resume after an interrupt); generation stops once the shard's share of ``count`` valid
samples is on disk.

Splits: ``train`` and ``test1`` use the seen layouts with disjoint task-seed ranges (test set one:
seen layouts, tasks never trained on); ``test2`` uses the unseen layouts.
"""

from __future__ import annotations

import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from ..robot.model import RobotModel
from ..scene.labels import SEGMENT_OBJECT, SEGMENT_PLACEMENT, SEGMENT_SCENE
from ..tasks import TargetBox, TaskType
from .config import DataConfig
from .expert import Expert
from .layouts import generate_layout, layout_seeds
from .problems import Problem, ProblemSampler
from .records import read_stats, unit_files, unit_path, write_summary, write_unit
from .scan import model_input, simulate_scan
from .voxels import LayoutGeometry

SPLITS = {"train": ("seen", 0), "test1": ("seen", 10_000_000), "test2": ("unseen", 10_000_000)}
TASKS = {"grasp": TaskType.GRASP, "place": TaskType.PLACE}


@dataclass(frozen=True)
class Job:
    """What to generate: split, task ("grasp" or "place"), valid samples wanted, shard I of N."""

    split: str
    task: str
    count: int
    output: str
    shard: tuple[int, int] = (0, 1)
    seed: int = 0
    store_points: bool = False
    layouts: int | None = None

    def __post_init__(self):
        if self.split not in SPLITS:
            raise ValueError(f"split must be one of {sorted(SPLITS)}, got {self.split!r}")
        if self.task not in TASKS:
            raise ValueError(f"task must be one of {sorted(TASKS)} (goal reaching reuses grasp), got {self.task!r}")
        i, n = self.shard
        if not (n >= 1 and 0 <= i < n):
            raise ValueError(f"shard must be I/N with 0 <= I < N, got {i}/{n}")
        if self.count < 1:
            raise ValueError(f"count must be >= 1, got {self.count}")


def parse_shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(v) for v in text.split("/"))
    except ValueError as exc:
        raise ValueError(f"--shard must look like I/N (e.g. 0/4), got {text!r}") from exc
    return i, n


def job_layouts(job: Job, config: DataConfig) -> list[int]:
    family, _ = SPLITS[job.split]
    n = config.layouts.seen_layouts if family == "seen" else config.layouts.unseen_layouts
    return layout_seeds(family, job.layouts or n)


def units(job: Job, config: DataConfig, max_units: int = 10_000_000):
    """Deterministic (unit index, layout seed, chunk) of this shard, layouts round-robin."""
    seeds = job_layouts(job, config)
    i, n = job.shard
    for u in range(i, max_units, n):
        yield u, seeds[u % len(seeds)], u // len(seeds)


def _sample_record(prob: Problem, res, robot: RobotModel, store_points: bool, config: DataConfig,
                   layout) -> dict:
    p = prob.params
    goal = prob.goals[res.goal_index]
    traj = torch.as_tensor(res.trajectory, dtype=torch.float32)
    final = robot.tcp_pose(traj[-1]).double().numpy()
    v = res.validation
    if prob.type == TaskType.GRASP:
        obj = layout.object(p["object_id"])
        rec = {"task": 1, "object_id": p["object_id"], "object_category": obj.spec.category,
               "object_seed": obj.spec.seed, "object_from_tcp": np.eye(4), "target_center": np.zeros(3),
               "target_size": np.zeros(3), "target_yaw": 0.0}
    else:
        rec = {"task": 2, "object_id": "", "object_category": p["object_category"], "object_seed": p["object_seed"],
               "object_from_tcp": p["object_from_tcp"], "target_center": p["target_center"],
               "target_size": p["target_size"], "target_yaw": p["target_yaw"]}
    rec.update({
        "layout_seed": prob.layout_seed, "task_seed": prob.task_seed, "start": prob.start, "q0": prob.q0,
        "trajectory": res.trajectory.astype(np.float32), "goal_pose": goal, "final_tcp": final,
        "min_clearance": np.float32(v.min_clearance), "min_target_clearance": np.float32(min(v.min_target_clearance, 9.0)),
        "min_held_clearance": np.float32(min(v.min_held_clearance, 9.0)),
        "goal_position_error": np.float32(v.goal_position_error),
        "goal_rotation_error_deg": np.float32(v.goal_rotation_error_deg),
    })
    if store_points:
        rec.update(stored_points(rec, layout, robot, config))
    return rec


def stored_points(rec: dict, layout, robot: RobotModel, config: DataConfig) -> dict[str, np.ndarray]:
    """A record's model input as a unit stores it: points (4608, 3) float16, segments (4608,) int8 and
    goal_scene_points (4096, 3) float16 (see ``record_points``)."""
    pts, seg, scene = record_points(rec, layout, robot, config)
    return {"points": pts.astype(np.float16), "segments": seg.astype(np.int8), "goal_scene_points": scene.astype(np.float16)}


def target_box_world(rec: dict) -> TargetBox | None:
    if int(rec["task"]) != 2:
        return None
    return TargetBox(np.asarray(rec["target_center"]), np.asarray(rec["target_size"]), float(rec["target_yaw"]))


def record_points(rec: dict, layout, robot: RobotModel, config: DataConfig):
    """Regenerate a record's model input: task points (4608, 3) + segments (4608,) and, for grasp
    records, the 4096 scene points of the goal-reaching view (target object counted as scene)."""
    seed = int(rec["task_seed"])
    start = np.asarray(rec["start"])
    if int(rec["task"]) == 1:
        pw, lab = simulate_scan(layout, start, config.scan, seed, target_object=str(rec["object_id"]))
        pts, seg = model_input(pw, lab, start, SEGMENT_OBJECT, seed)
        lab_goal = np.zeros_like(lab)
        scene, _ = model_input(pw, lab_goal, start, SEGMENT_OBJECT, seed, task_points=np.zeros((1, 3), np.float32))
        return pts, seg, scene[: int((seg == SEGMENT_SCENE).sum())]
    pw, lab = simulate_scan(layout, start, config.scan, seed, target_box=target_box_world(rec))
    pts, seg = model_input(pw, lab, start, SEGMENT_PLACEMENT, seed)
    return pts, seg, pts[seg == SEGMENT_SCENE]


def run_unit(job: Job, layout_seed: int, chunk: int, config: DataConfig, robot: RobotModel) -> tuple[list[dict], dict]:
    """Plan one unit; returns its validated records and stats."""
    t0 = time.perf_counter()
    _, offset = SPLITS[job.split]
    layout = generate_layout(layout_seed)
    geo = LayoutGeometry.build(layout, config.layouts.sdf_pitch, config.layouts.sdf_z_max,
                               fine_pitch=config.layouts.object_pitch)
    sampler = ProblemSampler(robot, geo, config.tasks)
    expert = Expert(robot, config.expert, seed=(job.seed * 1_000_003 + layout_seed * 7_919 + chunk) % 2**31)
    sampling, failures = Counter(), Counter()
    problems = []
    for k in range(config.tasks_per_unit):
        task_seed = offset + chunk * config.tasks_per_unit + k
        p = sampler.grasp(task_seed) if job.task == "grasp" else sampler.place(task_seed)
        if isinstance(p, str):
            sampling[p] += 1
        else:
            problems.append(p)
    records = []
    for b in range(0, len(problems), config.batch):
        batch = problems[b:b + config.batch]
        for prob, res in zip(batch, expert.solve(batch, config.tasks.approach_distance)):
            if res.ok:
                records.append(_sample_record(prob, res, robot, job.store_points, config, layout))
            else:
                failures[res.reason] += 1
    stats = {"layout_seed": layout_seed, "chunk": chunk, "attempts": config.tasks_per_unit,
             "sampling_failures": dict(sampling), "expert_failures": dict(failures), "valid": len(records),
             "seconds": time.perf_counter() - t0}
    return records, stats


def generate(job: Job, config: DataConfig, progress: bool = True) -> dict:
    """Generate until this shard's share of ``job.count`` valid samples exists; returns the summary."""
    torch.set_num_threads(config.torch_threads)
    i, n = job.shard
    want = job.count // n + (1 if i < job.count % n else 0)
    out = Path(job.output) / job.split / job.task
    robot = RobotModel()
    have = sum(int(read_stats(f)["valid"]) for f in unit_files(out) if _in_shard(f, job, config))
    t_start = time.perf_counter()
    bar = tqdm(total=want, initial=min(have, want), desc=f"{job.split}/{job.task} shard {i}/{n}", disable=not progress,
               unit="traj")
    for _, layout_seed, chunk in units(job, config):
        if have >= want:
            break
        path = unit_path(job.output, job.split, job.task, layout_seed, chunk)
        if path.exists():
            continue
        records, stats = run_unit(job, layout_seed, chunk, config, robot)
        write_unit(path, records, stats)
        have += len(records)
        bar.update(min(len(records), max(0, want - bar.n)))
    bar.close()
    return write_summary(out, {"split": job.split, "task": job.task, "shard": f"{i}/{n}",
                               "session_wall_seconds": round(time.perf_counter() - t_start, 1)})


def _in_shard(path: Path, job: Job, config: DataConfig) -> bool:
    seeds = job_layouts(job, config)
    layout_seed, chunk = (int(v) for v in path.stem.split("-")[1:3])
    if layout_seed not in seeds:
        return False
    u = chunk * len(seeds) + seeds.index(layout_seed)
    return u % job.shard[1] == job.shard[0]
