"""On-disk dataset format: one compressed ``.npz`` per work unit, a directory per (split, task).

Layout: ``<root>/<split>/<task>/unit-<layout seed>-<chunk>.npz`` plus ``summary.json`` beside
them. A unit holds n validated samples as stacked arrays (n may be 0) and ``stats`` (a JSON string:
attempts, failures by reason, seconds). Shards are disjoint sets of units, so merging is copying
the files into one directory; ``summarize`` rebuilds the summary from whatever units are there.

Arrays per sample (world = the layout's frame; base = robot-centric at the start):

- task int64 (1 grasp, 2 place; goal reaching reuses grasp records), layout_seed, task_seed int64
- start (3,) world base pose x, y, yaw; q0 (10,) robot-centric start (base joints 0)
- trajectory (50, 10) float32 robot-centric expert trajectory; goal_pose (4, 4) base-frame TCP goal
  the expert chose; final_tcp (4, 4) base-frame TCP pose at the last waypoint
- object_id str (grasp target in the layout, "" for place); object_category str, object_seed int64
  (the held object of a placement; the grasp target's own otherwise)
- object_from_tcp (4, 4) in-hand transform (identity for grasp); target_center (3,) world,
  target_size (3,), target_yaw: the placement area box (zeros for grasp)
- metrics: min_clearance, min_target_clearance, min_held_clearance, goal_position_error,
  goal_rotation_error_deg (float32)
- optional, training shards only: points (4608, 3) float16 model input (base frame) with segments
  (4608,) int8; goal_scene_points (4096, 3) float16 for the goal-reaching view of a grasp record.
  Without them the loader regenerates the points deterministically from the seeds.
"""

from __future__ import annotations

import json
import os
from collections import Counter
from pathlib import Path

import numpy as np

FIELDS_FLOAT = ("min_clearance", "min_target_clearance", "min_held_clearance", "goal_position_error",
                "goal_rotation_error_deg")


def unit_path(root: str | Path, split: str, task: str, layout_seed: int, chunk: int) -> Path:
    return Path(root) / split / task / f"unit-{layout_seed:07d}-{chunk:04d}.npz"


def write_unit(path: Path, samples: list[dict], stats: dict) -> None:
    """Write samples (dicts of the fields above) atomically (tmp file + rename)."""
    arrays = {key: np.stack([np.asarray(s[key]) for s in samples]) for key in samples[0]} if samples else {}
    write_arrays(path, arrays, stats)


def write_arrays(path: Path, arrays: dict[str, np.ndarray], stats: dict) -> None:
    """Write a unit's stacked sample arrays (as ``read_unit`` returns them) atomically."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp.npz")
    np.savez_compressed(tmp, stats=np.array(json.dumps(stats)), **arrays)
    os.replace(tmp, path)


def read_unit(path: Path) -> tuple[dict[str, np.ndarray], dict]:
    with np.load(path, allow_pickle=False) as z:
        data = {k: z[k] for k in z.files if k != "stats"}
        stats = json.loads(str(z["stats"]))
    return data, stats


def read_stats(path: Path) -> dict:
    """Only a unit's ``stats`` (the sample arrays are not decompressed)."""
    with np.load(path, allow_pickle=False) as z:
        return json.loads(str(z["stats"]))


def unit_files(directory: str | Path, recursive: bool = False) -> list[Path]:
    """The unit files in ``directory`` (and, if ``recursive``, in every directory below it), sorted."""
    root = Path(directory)
    if recursive:  # rglob("*") also lists symlinked directories, which "**/unit-*.npz" would skip
        return sorted({f for d in [root, *root.rglob("*")] if d.is_dir() for f in unit_files(d)})
    return sorted(root.glob("unit-*.npz"))


def summarize(directory: str | Path) -> dict:
    """Summary of all units in a (split, task) directory: counts, failures by reason, timings."""
    attempts, valid, seconds = 0, 0, 0.0
    sampling, expert = Counter(), Counter()
    layouts = set()
    files = unit_files(directory)
    for f in files:
        st = read_stats(f)
        attempts += st["attempts"]
        valid += st["valid"]
        seconds += st["seconds"]
        sampling.update(st["sampling_failures"])
        expert.update(st["expert_failures"])
        layouts.add(st["layout_seed"])
    planned = attempts - sum(sampling.values())
    return {
        "units": len(files), "layouts": len(layouts), "attempts": attempts, "planned": planned, "valid": valid,
        "expert_success_rate": valid / planned if planned else 0.0,
        "sampling_failures": dict(sorted(sampling.items())), "expert_failures": dict(sorted(expert.items())),
        "worker_seconds": round(seconds, 1),
        "worker_seconds_per_valid": round(seconds / valid, 3) if valid else None,
    }


def write_summary(directory: str | Path, extra: dict | None = None) -> dict:
    s = summarize(directory)
    s.update(extra or {})
    Path(directory, "summary.json").write_text(json.dumps(s, indent=2) + "\n")
    return s
