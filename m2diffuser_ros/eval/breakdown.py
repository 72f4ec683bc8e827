"""Where the failures are: failures.json and failures.md of an evaluation, per (set, task, method).

A failure is a task without a published success (outcome.py). Each is counted

- by reason (outcome.failure_reason): refused, published and colliding with the ground truth,
  beyond joint limits, task check failed, physics failed, method raised; the refused plans whose
  trajectory would have succeeded, or collides, against the ground truth are counted beside them;
- by the body part of the first ground-truth collision (metrics.BODY_PARTS, "self" for a
  self-collision alone), over the failures whose trajectory collides, refused or published;
- by the support furniture of the task (cases.record_support) against the tasks on it;
- by the waypoint range of the first violation (scene or self-collision, joint limits).

Regenerate from an evaluation folder without planning again:

    python -m m2diffuser_ros.eval.breakdown docs/results

Records written before the support kind was stored get it from their case's record (the test-set
directory in the case's meta) when that directory is found.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter, defaultdict
from functools import lru_cache
from pathlib import Path

from .metrics import BODY_PARTS
from .outcome import REASON_TITLES, REASONS, failure_reason, ground_truth_success, published, published_success

PARTS = (*BODY_PARTS, "self", "unknown")
PART_TITLES = {"base": "base", "arm": "arm", "gripper": "gripper", "held_object": "held object", "self": "self only",
               "unknown": "not stored"}
BIN = 10  # waypoints per range


def collision_part(record: dict) -> str:
    """Body part of the first ground-truth collision of a record's trajectory ("" when it is free)."""
    m = record.get("metrics") or {}
    if m.get("scene_collision"):
        return m.get("collision_part") or "unknown"
    return "self" if m.get("self_collision") else ""


def first_violation(record: dict) -> int | None:
    """First waypoint of a ground-truth violation (scene or self-collision, joint limits); None when
    the trajectory has none, -1 when it has one but the record does not say where."""
    m = record.get("metrics") or {}
    if not (m.get("scene_collision") or m.get("self_collision") or m.get("joint_limit_violation")):
        return None
    w = m.get("first_violation_waypoint", m.get("collision_waypoint", -1) if m.get("scene_collision") else -1)
    return int(w) if w is not None else -1


def waypoint_range(w: int, width: int = BIN) -> str:
    """"0-9", "10-19", ... ("unknown" for -1)."""
    if w < 0:
        return "unknown"
    lo = (w // width) * width
    return f"{lo}-{lo + width - 1}"


def _range_key(label: str) -> tuple[int, int]:
    return (1, 0) if label == "unknown" else (0, int(label.split("-")[0]))


def group_breakdown(records: list[dict]) -> dict:
    """The breakdown of one (set, task, method)'s records (see the module docstring)."""
    failures = [r for r in records if not published_success(r)]
    reasons = Counter(failure_reason(r) for r in failures)
    refused = [r for r in failures if failure_reason(r) == "refused"]
    parts = Counter(p for p in map(collision_part, failures) if p)
    part_reason: dict[str, Counter] = defaultdict(Counter)
    for r in failures:
        if p := collision_part(r):
            part_reason[failure_reason(r)][p] += 1
    support_tasks = Counter(r.get("support") or "unknown" for r in records)
    support_fail = Counter(r.get("support") or "unknown" for r in failures)
    ranges = Counter(waypoint_range(w) for w in map(first_violation, failures) if w is not None)
    cases: dict[str, list[str]] = defaultdict(list)
    for r in failures:
        cases[failure_reason(r)].append(r.get("case_id", ""))
    n = len(records)
    return {
        "n": n, "published": sum(map(published, records)), "published_success": n - len(failures),
        "success": sum(map(ground_truth_success, records)), "failures": len(failures),
        "by_reason": {k: reasons.get(k, 0) for k in REASONS},
        "refused_gt_success": sum(map(ground_truth_success, refused)),
        "refused_gt_colliding": sum(bool(collision_part(r)) for r in refused),
        "colliding": sum(parts.values()),
        "by_part": {k: parts.get(k, 0) for k in PARTS},
        "by_part_reason": {k: {p: part_reason[k].get(p, 0) for p in PARTS} for k in REASONS if k in part_reason},
        "by_support": {k: {"tasks": support_tasks[k], "failures": support_fail.get(k, 0)} for k in sorted(support_tasks)},
        "violating": sum(ranges.values()),
        "by_waypoint": {k: ranges[k] for k in sorted(ranges, key=_range_key)},
        "cases": {k: sorted(v) for k, v in cases.items()},
    }


def breakdown(records: list[dict]) -> dict:
    """{"waypoint_bin": BIN, "groups": [one dict per (set, task, method) in the report's order]}."""
    from .config import SETS, TASKS
    from .methods import label
    from .report import _order, method_order

    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["set"], r["task"], r["method"])].append(r)
    sets, tasks, methods = _order(records, "set", SETS), _order(records, "task", TASKS), method_order(records)
    keys = sorted(groups, key=lambda k: (sets.index(k[0]), tasks.index(k[1]), methods.index(k[2])))
    return {"waypoint_bin": BIN,
            "groups": [{"set": s, "task": t, "method": m, "label": label(m), **group_breakdown(groups[(s, t, m)])}
                       for s, t, m in keys]}


# ------------------------------------------------------------------------------------ markdown
def _pct(k: int, n: int) -> str:
    return f"{k} ({100.0 * k / n:.0f} %)" if n and k else str(k)


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return out + ["| " + " | ".join(r) + " |" for r in rows] + [""]


def markdown(b: dict) -> list[str]:
    """failures.md: four compact tables (reasons, body parts, supports, waypoint ranges)."""
    from .report import SET_TITLES, TASK_TITLES

    gs = b["groups"]

    def head(g):
        return [SET_TITLES.get(g["set"], g["set"]), TASK_TITLES.get(g["task"], g["task"]), g["label"]]

    lines = ["# Where the failures are", "",
             "A failure is a task without a published success: the plan was not published (the planner's validity "
             "check refused every candidate) or it fails against the ground truth (physics for grasping and placement "
             "when the run had --physics). Case ids per reason are in failures.json. Regenerate: "
             "`python -m m2diffuser_ros.eval.breakdown <eval folder>`.", "",
             "## By reason", "",
             "Each failure counted once, under its first reason in this order. The last two columns: refused plans "
             "whose trajectory would have succeeded against the ground truth, and refused plans that collide in it.", ""]
    reasons = [k for k in REASONS if k not in ("joint_limits", "error") or any(g["by_reason"][k] for g in gs)]
    rows = [head(g) + [str(g["n"]), _pct(g["published_success"], g["n"]), str(g["failures"])]
            + [_pct(g["by_reason"][k], g["failures"]) for k in reasons]
            + [str(g["refused_gt_success"]), str(g["refused_gt_colliding"])] for g in gs]
    lines += _table(["Test set", "Task", "Method", "Tasks", "Published & successful", "Failures"]
                    + [REASON_TITLES[k] for k in reasons] + ["Refused, GT success", "Refused, GT colliding"], rows)
    lines += ["## By body part of the first ground-truth collision", "",
              "Over the failures whose trajectory collides with the ground truth, refused or published: the part "
              "deepest in the scene at the first colliding waypoint (base: base_link; arm: the Gen3 links; gripper: "
              "flange and fingers; held object: placement). Self only: a self-collision without scene contact.", ""]
    parts = [p for p in PARTS if p not in ("held_object", "self", "unknown") or any(g["by_part"][p] for g in gs)]
    rows = [head(g) + [str(g["colliding"])] + [_pct(g["by_part"][p], g["colliding"]) for p in parts] for g in gs]
    lines += _table(["Test set", "Task", "Method", "Colliding failures"] + [PART_TITLES[p] for p in parts], rows)
    kinds = sorted({k for g in gs for k in g["by_support"]}, key=lambda k: (k == "unknown", k))
    lines += ["## By support furniture", "",
              "Failures / tasks on each kind of furniture the target rests on (goal reaching, grasping) or the object "
              "goes onto (placement).", ""]
    rows = [head(g) + [(f"{g['by_support'][k]['failures']} / {g['by_support'][k]['tasks']}" if k in g["by_support"]
                        else "—") for k in kinds] for g in gs]
    lines += _table(["Test set", "Task", "Method"] + kinds, rows)
    ranges = sorted({k for g in gs for k in g["by_waypoint"]}, key=_range_key)
    lines += ["## By waypoint of the first violation", "",
              "Over the failures with a ground-truth violation (scene or self-collision, joint limits): the range of "
              f"the first violating waypoint ({b['waypoint_bin']} waypoints per range).", ""]
    rows = [head(g) + [str(g["violating"])] + [_pct(g["by_waypoint"].get(k, 0), g["violating"]) for k in ranges] for g in gs]
    lines += _table(["Test set", "Task", "Method", "Violating failures"] + ranges, rows)
    return lines


def write_breakdown(records: list[dict], out: str | Path) -> Path:
    """failures.json and failures.md in ``out``; returns the path of failures.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    b = breakdown(records)
    (out / "failures.json").write_text(json.dumps(b, indent=1))
    (out / "failures.md").write_text("\n".join(markdown(b)))
    return out / "failures.md"


# ------------------------------------------------------------------------- stored raw records
@lru_cache(maxsize=16)
def _records(directory: str) -> dict:
    from ..data.dataset import load_records

    return load_records(Path(directory))


@lru_cache(maxsize=64)
def _layout(seed: int):
    from ..data.layouts import generate_layout

    return generate_layout(seed)


def _directory(name: str) -> Path | None:
    for p in (Path(name), Path(__file__).resolve().parents[2] / name):
        if p.is_dir():
            return p
    return None


def fill_support(records: list[dict]) -> int:
    """Set "support" on records without it from their case's test-set record (records loaded with
    ``load_results(out, with_case=True)``); returns how many were filled."""
    from .cases import record_support

    filled = 0
    for r in records:
        meta = (r.get("case") or {}).get("meta") or {}
        if r.get("support") or "record" not in meta or not meta.get("directory"):
            continue
        d = _directory(meta["directory"])
        if d is None:
            continue
        recs = _records(str(d))
        i = int(meta["record"])
        if not recs or i >= len(recs["layout_seed"]):
            continue
        rec = {k: v[i] for k, v in recs.items()}
        r["support"] = record_support(rec, _layout(int(rec["layout_seed"])))[0]
        filled += bool(r["support"])
    return filled


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m m2diffuser_ros.eval.breakdown", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folder", help="an m2diffuser-eval output folder (with raw/)")
    p.add_argument("--out", default=None, help="where to write failures.json / failures.md (default: the folder)")
    args = p.parse_args(argv)
    from .runner import load_results

    records = load_results(args.folder, with_case=True)
    if not records:
        print(f"no raw results under {Path(args.folder) / 'raw'}", file=sys.stderr)
        return 1
    fill_support(records)
    for r in records:
        r.pop("case", None)
    print(write_breakdown(records, args.out or args.folder))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
