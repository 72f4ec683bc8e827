"""Strip a dataset's stored model-input points for transfer, and restore them where training runs.

A training unit with stored points (``generate --store-points``) holds ~47 KB per record, one without
them ~2.9 KB: the 19,000-record training split is ~900 MB with points and ~55 MB without. The points
regenerate deterministically from each record's seeds (``generate.record_points``, ~0.2 s per record
on one core), so a split can travel without them (to another machine, a GPU box) and get them back
there in parallel, identical to what ``--store-points`` writes.
"""

from __future__ import annotations

import multiprocessing as mp
import shutil
from functools import lru_cache
from pathlib import Path

import numpy as np

from .records import read_unit, unit_files, write_arrays

POINT_FIELDS = ("points", "segments", "goal_scene_points")
MODES = ("strip", "restore")


def strip_unit(source: Path, target: Path) -> int:
    """Copy a unit without its point arrays; returns its record count."""
    data, stats = read_unit(source)
    write_arrays(target, {k: v for k, v in data.items() if k not in POINT_FIELDS}, stats)
    return len(data.get("task", ()))


@lru_cache(maxsize=2)
def _robot_and_config(config_path: str | None):
    """The robot model and data config of this process (built once; one torch thread per process)."""
    import torch

    from ..robot import RobotModel
    from .config import load_data_config

    torch.set_num_threads(1)
    return RobotModel(), load_data_config(config_path)


def restore_unit(source: Path, target: Path, config_path: str | None = None) -> int:
    """Copy a unit with the point arrays regenerated from its records' seeds; returns its record count."""
    from .generate import stored_points
    from .layouts import generate_layout

    data, stats = read_unit(source)
    count = len(data.get("task", ()))
    if count and not all(k in data for k in POINT_FIELDS):
        robot, config = _robot_and_config(config_path)
        layout = generate_layout(int(data["layout_seed"][0]))  # a unit is one layout's work (unit-<layout>-<chunk>)
        fields = [stored_points({k: v[i] for k, v in data.items()}, layout, robot, config) for i in range(count)]
        data.update({k: np.stack([f[k] for f in fields]) for k in POINT_FIELDS})
    write_arrays(target, data, stats)
    return count


def _convert(args) -> int:
    mode, source, target, config_path = args
    return strip_unit(source, target) if mode == "strip" else restore_unit(source, target, config_path)


def convert_directory(mode: str, source: str | Path, target: str | Path, workers: int = 1,
                      config_path: str | None = None) -> dict:
    """Strip or restore the points of every unit of a (split, task) directory into ``target``.

    Units already in ``target`` are skipped (resumable; writes are atomic). The summary is copied.
    Returns {"units": converted now, "skipped": already there, "records": records converted now}.
    """
    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    source, target = Path(source), Path(target)
    if source.resolve() == target.resolve():
        raise ValueError(f"target {target} is the source directory: write to another directory")
    units = unit_files(source)
    if not units:
        raise FileNotFoundError(f"no unit-*.npz files in {source}")
    todo = [(mode, u, target / u.name, config_path) for u in units if not (target / u.name).exists()]
    if workers > 1 and len(todo) > 1:
        with mp.get_context("spawn").Pool(workers) as pool:
            records = sum(pool.imap_unordered(_convert, todo))
    else:
        records = sum(_convert(job) for job in todo)
    if (source / "summary.json").exists():
        shutil.copyfile(source / "summary.json", target / "summary.json")
    return {"mode": mode, "units": len(todo), "skipped": len(units) - len(todo), "records": records}
