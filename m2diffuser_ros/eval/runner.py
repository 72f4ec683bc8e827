"""The evaluation loop: every method on every case with the same seed, one raw JSON per case.

Raw results go to ``<out>/raw/<set>/<task>/<case_id>.json`` as soon as a method finishes, so an
interrupted run resumes where it stopped (a case whose methods are all on disk is not even built).
Without resume the given methods run again; other methods' results in the file are kept.
A method that raises on a case is recorded with its error and counted as a failure; the run goes on.
A record names its case (ids, object category, support furniture kind), the method, its metrics
(metrics.evaluate_trajectory, with where it failed) and the method's info (the planner's verdict
and path).
"""

from __future__ import annotations

import json
import math
import time
import traceback
from pathlib import Path

import numpy as np
from tqdm import tqdm

from ..robot import RobotModel
from .config import EvalConfig
from .methods import label
from .metrics import evaluate_trajectory

UNBUILDABLE = "case could not be built"


class CaseList:
    """A list of EvalCase objects with the interface of cases.DatasetCases (len, case_id, [i])."""

    def __init__(self, cases: list, set_name: str | None = None, task_name: str | None = None):
        self.cases = list(cases)
        self.set_name = set_name or (self.cases[0].set_name if self.cases else "")
        self.task_name = task_name or (self.cases[0].task_name if self.cases else "")

    def __len__(self) -> int:
        return len(self.cases)

    def case_id(self, i: int) -> str:
        return self.cases[i].case_id

    def __getitem__(self, i: int):
        return self.cases[i]


def raw_path(out: Path, set_name: str, task_name: str, case_id: str) -> Path:
    return Path(out) / "raw" / set_name / task_name / f"{case_id}.json"


def _jsonable(value):
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, (np.floating, float)):
        return None if not math.isfinite(float(value)) else round(float(value), 6)
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    return value


def _write(path: Path, data: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(_jsonable(data), separators=(",", ":")))
    tmp.replace(path)


def evaluate_case(case, methods, robot: RobotModel, config: EvalConfig, seed: int, done: dict | None = None,
                  save_trajectories: bool = False, on_result=None, physics=None) -> dict:
    """Run ``methods`` on one case (skipping those in ``done``); returns {method: record}.

    physics: a physics.PhysicsConfig to judge grasping and placement in MuJoCo instead of the
    geometric checks (both verdicts are kept in the metrics), or None."""
    results = dict(done or {})
    for method in methods:
        if method.name in results or case.task_name not in method.tasks:
            continue
        t0 = time.perf_counter()
        record = {"case_id": case.case_id, "set": case.set_name, "task": case.task_name, "index": case.index,
                  "category": case.category, "support": getattr(case, "support", ""), "method": method.name,
                  "label": label(method.name), "seed": seed, "solve_time_s": None, "metrics": None, "info": {}, "error": None}
        try:
            out = method.run(case, seed)
            record["solve_time_s"], record["info"] = out.solve_time_s, out.info
            if out.trajectory is not None:
                record["metrics"] = evaluate_trajectory(robot, out.trajectory, case.task, case.collision, config.metrics,
                                                        case.object_points, case.expert)
                if physics is not None:
                    from ..physics.check import apply_physics

                    record["metrics"] = apply_physics(record["metrics"], case, out.trajectory, physics, seed, robot)
                if save_trajectories:
                    record["trajectory"] = np.round(out.trajectory, 6).tolist()
        except Exception as exc:  # one failing method must not end a multi-hour run
            record["error"] = f"{type(exc).__name__}: {exc}"
            record["info"]["traceback"] = traceback.format_exc(limit=4)
        record["eval_wall_s"] = time.perf_counter() - t0
        results[method.name] = record
        if on_result is not None:
            on_result(record)
    return results


def run(groups, methods, robot: RobotModel, config: EvalConfig, out: str | Path, resume: bool = True,
        progress: bool = True, save_trajectories: bool = False, physics=None) -> list[dict]:
    """Evaluate ``methods`` on every case of ``groups`` (DatasetCases / CaseList objects).

    physics: see ``evaluate_case``; stored grasp / placement results without a physics verdict are
    then run again.

    The seed of case i is ``config.seed + i`` for every method. Returns all records (also those
    found on disk when resuming).
    """
    out = Path(out)
    total = sum(len(g) * sum(g.task_name in m.tasks for m in methods) for g in groups)
    bar = tqdm(total=total, desc="m2diffuser-eval", unit="plan", disable=not progress, dynamic_ncols=True)
    records: list[dict] = []
    try:
        for g in groups:
            for i in range(len(g)):
                path = raw_path(out, g.set_name, g.task_name, g.case_id(i))
                stored = json.loads(path.read_text()) if path.is_file() else {}
                rerun = set() if resume else {m.name for m in methods}
                done = {k: v for k, v in stored.get("results", {}).items()
                        if k not in rerun and not str(v.get("error") or "").startswith(UNBUILDABLE)
                        and not (physics is not None and g.task_name in ("grasp", "place") and v.get("metrics")
                                 and "physics" not in v["metrics"])}
                todo = [m for m in methods if g.task_name in m.tasks and m.name not in done]
                bar.update(sum(g.task_name in m.tasks for m in methods) - len(todo))
                if not todo:
                    records += [done[m.name] for m in methods if m.name in done]
                    continue
                t0 = time.perf_counter()
                try:
                    case = g[i]
                except Exception as exc:  # a broken record fails every method alike and is listed in the report
                    failed = _unbuildable(g, i, todo, config.seed + i, f"{UNBUILDABLE}: {type(exc).__name__}: {exc}")
                    _write(path, {"case": {"case_id": g.case_id(i), "set": g.set_name, "task": g.task_name, "index": i},
                                  "results": {**done, **{r["method"]: r for r in failed}}})
                    records += [done[m.name] for m in methods if m.name in done] + failed
                    bar.update(len(todo))
                    continue
                build_s = time.perf_counter() - t0
                data = {"case": {"case_id": case.case_id, "set": case.set_name, "task": case.task_name,
                                 "index": case.index, "category": case.category, "meta": case.meta,
                                 "build_s": stored.get("case", {}).get("build_s", build_s)},
                        "results": done}

                def saved(record, data=data, path=path):
                    data["results"][record["method"]] = record
                    _write(path, data)
                    bar.set_postfix_str(f"{record['case_id']} {record['method']}"
                                        f"{' ok' if record['metrics'] and record['metrics']['success'] else ''}")
                    bar.update(1)

                results = evaluate_case(case, todo, robot, config, config.seed + i, done, save_trajectories, saved,
                                        physics)
                records += [results[m.name] for m in methods if m.name in results]
    finally:
        bar.close()
    return records


def _unbuildable(group, i: int, methods, seed: int, error: str) -> list[dict]:
    """Failure records for a case that did not build (retried on resume)."""
    return [{"case_id": group.case_id(i), "set": group.set_name, "task": group.task_name, "index": i, "category": "",
             "support": "", "method": m.name, "label": label(m.name), "seed": seed, "solve_time_s": None, "metrics": None,
             "info": {}, "error": error} for m in methods]


def load_results(out: str | Path, with_case: bool = False) -> list[dict]:
    """Every record under ``<out>/raw`` (sorted by set, task, case, method); with_case: each record
    also gets its case's stored description (ids, meta) under "case"."""
    records = []
    for f in sorted((Path(out) / "raw").rglob("*.json")):
        data = json.loads(f.read_text())
        build_s = data.get("case", {}).get("build_s")
        for r in data.get("results", {}).values():
            r.setdefault("build_s", build_s)
            if with_case:
                r["case"] = data.get("case", {})
            records.append(r)
    return records
