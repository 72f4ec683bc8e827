"""Physics vs geometric checks in the benchmark report: per (set, task, method) both success rates,
the agreement rate of the two task checks and the cases where they disagree; and Table IV per
object category with both checks side by side."""

from __future__ import annotations

from collections import defaultdict


def has_physics(records: list[dict]) -> bool:
    return any((r.get("metrics") or {}).get("physics") is not None for r in records)


def _pct(flags: list[bool]) -> str:
    return f"{100.0 * sum(flags) / len(flags):.2f}" if flags else "—"


def agreement_rows(records: list[dict]) -> list[dict]:
    """One row per (set, task, method) over the physics-checked trajectories."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        m = r.get("metrics") or {}
        if m.get("physics") is not None:
            groups[(r["set"], r["task"], r["method"])].append(r)
    rows = []
    for (s, t, meth), rs in groups.items():
        ms = [r["metrics"] for r in rs]
        geo, phys = [m["geometric_task_ok"] for m in ms], [m["task_ok"] for m in ms]
        agree = [a == b for a, b in zip(geo, phys)]
        errors = sum(1 for m in ms if m["physics"].get("error"))
        walls = sorted(m["physics"].get("check_wall_s", m["physics"].get("wall_s", 0.0)) or 0.0 for m in ms)
        rows.append({"set": s, "task": t, "method": meth, "label": rs[0].get("label", meth), "n": len(rs),
                     "geometric_task_pct": _pct(geo), "physics_task_pct": _pct(phys),
                     "geometric_success_pct": _pct([m["geometric_success"] for m in ms]),
                     "physics_success_pct": _pct([m["success"] for m in ms]), "agreement_pct": _pct(agree),
                     "geo_only": [r["case_id"] for r, a, b in zip(rs, geo, phys) if a and not b],
                     "phys_only": [r["case_id"] for r, a, b in zip(rs, geo, phys) if b and not a],
                     "robot_scene_contact_pct": _pct([_touched(m["physics"]) for m in ms]),
                     "errors": errors, "median_check_s": walls[len(walls) // 2] if walls else float("nan")})
    return rows


def _touched(physics: dict) -> bool:
    """Whether the simulated robot touched the scene (furniture, walls, other objects) at all."""
    return bool(((physics.get("contacts") or {}).get("sampled_steps") or {}).get("robot-scene", 0) > 0)


def _table(header: list[str], body: list[list[str]]) -> list[str]:
    return (["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
            + ["| " + " | ".join(b) + " |" for b in body] + [""])


def physics_tables(records: list[dict], set_titles: dict, task_titles: dict) -> list[str]:
    """Markdown lines: the agreement table, the disagreements, and Table IV with both checks."""
    rows = agreement_rows(records)
    if not rows:
        return []
    lines = ["## Physics-checked grasping and placement (MuJoCo) against the geometric checks", "",
             "Task check: physics = the simulated protocol (grasp: close, lift 10 cm, object within 2 cm / 15° of the "
             "gripper; placement: release, 600 steps, overlap ≥ 0.5, at rest, upright on the support); geometric = the "
             "checks of issue 8. Success also needs no collision / joint-limit violation (ground truth). Agreement: "
             "share of trajectories where both task checks give the same verdict. Robot–scene contact: share of "
             "simulations in which the robot touched furniture, walls or other objects (exact meshes; the geometric "
             "collision check uses a 2 cm voxel ground truth).", ""]
    body = [[set_titles.get(r["set"], r["set"]), task_titles.get(r["task"], r["task"]), r["label"], str(r["n"]),
             r["physics_success_pct"], r["geometric_success_pct"], r["physics_task_pct"], r["geometric_task_pct"],
             r["agreement_pct"], str(len(r["geo_only"])), str(len(r["phys_only"])), r["robot_scene_contact_pct"],
             f"{r['median_check_s']:.2f}"]
            for r in rows]
    lines += _table(["Test set", "Task", "Method", "Plans", "Success, physics (%)", "Success, geometric (%)",
                     "Task check, physics (%)", "Task check, geometric (%)", "Agreement (%)", "geo ✓ phys ✗",
                     "geo ✗ phys ✓", "Robot–scene contact (%)", "Median s / check"], body)
    dis = [(r, kind, cid) for r in rows for kind, ids in (("geometric ✓, physics ✗", r["geo_only"]),
                                                          ("geometric ✗, physics ✓", r["phys_only"])) for cid in ids]
    if dis:
        lines += ["Disagreements:", ""]
        lines += [f"- {cid} ({r['method']}): {kind}" for r, kind, cid in dis[:60]] + [""]
    lines += _category_both(records, set_titles, task_titles)
    return lines


def _category_both(records: list[dict], set_titles: dict, task_titles: dict) -> list[str]:
    recs = [r for r in records if (r.get("metrics") or {}).get("physics") is not None or
            (r["task"] in ("grasp", "place") and r.get("metrics") is None)]
    keys = list(dict.fromkeys((r["set"], r["task"]) for r in recs))
    lines = ["## Table IV with both checks: success (%) per object category, physics / geometric", ""]
    for s, t in keys:
        rs = [r for r in recs if (r["set"], r["task"]) == (s, t)]
        cats = sorted({r["category"] for r in rs if r.get("category")})
        methods = list(dict.fromkeys(r["method"] for r in rs))
        lines += [f"**{set_titles.get(s, s)}, {task_titles.get(t, t)}** (tasks per category in the header)", ""]
        body = []
        for meth in methods:
            row = [rs_[0].get("label", meth) for rs_ in [[r for r in rs if r["method"] == meth]]]
            for c in ["all", *cats]:
                sel = [r for r in rs if r["method"] == meth and (c == "all" or r["category"] == c)]
                phys = [bool(r.get("metrics") and r["metrics"]["success"]) for r in sel]
                geo = [bool(r.get("metrics") and r["metrics"].get("geometric_success")) for r in sel]
                row.append(f"{_pct(phys)} / {_pct(geo)}")
            body.append(row)
        counts = {c: sum(1 for r in rs if r["method"] == methods[0] and r["category"] == c) for c in cats}
        lines += _table(["Method", "All"] + [f"{c} ({counts[c]})" for c in cats], body)
    return lines
