"""results.md (tables shaped like the paper's II, III, IV, V), results.csv and PNG plots from raw records,
with the failure breakdown (breakdown.py) beside them.

Rows are grouped by test set, task and method in the order the methods were given (the paper's
order: expert, with optimization, without, Langevin, OMPL). Percentages over tasks; times in s;
depths in cm; path lengths in m and degrees. Success leads as a robot sees it: published (the
planner's validity check passed) and successful against the ground truth (outcome.py); the
ground-truth success of every returned trajectory, published or not, stays beside it.
"""

from __future__ import annotations

import csv
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from .config import SETS, TASKS
from .methods import label
from .metrics import aggregate
from .outcome import published_success

SET_TITLES = {"one": "Test set one (seen layouts)", "two": "Test set two (unseen layouts)"}
TASK_TITLES = {"goal": "goal reaching", "grasp": "grasping", "place": "placement"}
CSV_FIELDS = ("set", "task", "method", "label", "category", "n", "planned", "errors", "published_success_pct",
              "success_pct", "published_pct", "path_sampled_pct", "path_repaired_pct", "path_fallback_pct", "time_mean_s",
              "time_std_s", "time_median_s", "time_all_mean_s", "time_all_p50_s", "time_all_p95_s", "time_all_p99_s", "collision_pct", "scene_collision_pct", "self_collision_pct",
              "depth_mean_cm", "depth_median_cm", "config_sparc", "ee_sparc", "smooth_pct", "smooth_paper_pct",
              "joint_violation_pct", "step_violation_pct", "task_ok_pct", "ee_path_m_mean", "ee_path_m_std",
              "ee_path_deg_mean", "ee_path_deg_std", "path_ratio_m_median", "path_ratio_deg_median",
              "position_error_median_m", "orientation_error_median_deg", "eval_wall_mean_s")


def _order(records: list[dict], key: str, preferred) -> list[str]:
    present = list(dict.fromkeys(r[key] for r in records))
    return [p for p in preferred if p in present] + [p for p in present if p not in preferred]


def method_order(records: list[dict]) -> list[str]:
    pref = ["expert", "guided", "guided-raw", "unguided", "unguided-raw"]
    langevin = sorted({r["method"] for r in records if r["method"].startswith("langevin-")}, key=lambda n: int(n.split("-")[1]))
    return _order(records, "method", pref + langevin + ["ompl", "ompl-gt"])


def summarize(records: list[dict]) -> list[dict]:
    """One row per (set, task, method, category); category "all" pools the categories."""
    groups: dict[tuple, list[dict]] = defaultdict(list)
    for r in records:
        groups[(r["set"], r["task"], r["method"], "all")].append(r)
        if r["task"] in ("grasp", "place") and r.get("category"):
            groups[(r["set"], r["task"], r["method"], r["category"])].append(r)
    rows = []
    for (s, t, m, c), rs in groups.items():
        wall = [x.get("eval_wall_s") for x in rs if x.get("eval_wall_s") is not None]
        rows.append({"set": s, "task": t, "method": m, "label": label(m), "category": c, **aggregate(rs),
                     "eval_wall_mean_s": float(np.mean(wall)) if wall else float("nan")})
    sets, tasks, methods = _order(records, "set", SETS), _order(records, "task", TASKS), method_order(records)
    rows.sort(key=lambda row: (sets.index(row["set"]), tasks.index(row["task"]), methods.index(row["method"]),
                               row["category"] != "all", row["category"]))
    return rows


def write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS, extrasaction="ignore")
        w.writeheader()
        for row in rows:
            w.writerow({k: (round(v, 5) if isinstance(v, float) and math.isfinite(v) else ("" if isinstance(v, float) else v))
                        for k, v in row.items()})


def _f(v, digits: int = 2) -> str:
    return "—" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{digits}f}"


def _pm(m, s, digits: int = 2) -> str:
    return "—" if not math.isfinite(m) else f"{m:.{digits}f} ± {s:.{digits}f}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return out + [""]


def tables(rows: list[dict]) -> list[str]:
    """The markdown tables (list of lines)."""
    main = [r for r in rows if r["category"] == "all"]
    keys = list(dict.fromkeys((r["set"], r["task"]) for r in main))
    lines = ["## Table II: success and solving time", "",
             "Published & successful: the plan was published (the planner's validity check passed; the expert's and "
             "OMPL's returned paths count as published) and succeeds against the ground truth. Success: the task "
             "check passes and the trajectory is free of scene collision, self-collision and joint-limit violations "
             "(ground truth geometry), published or not. Time: wall time of the successful plans, mean ± std "
             "(median beside it); the expert's time is not measured per task. The last column: percentiles of every "
             "plan's time, successful or not (the latency a caller sees).", ""]
    body = [[SET_TITLES.get(s, s), TASK_TITLES.get(t, t), r["label"], f"{r['n']}", _f(r["published_success_pct"]),
             _f(r["success_pct"]), _pm(r["time_mean_s"], r["time_std_s"]), _f(r["time_median_s"]),
             " / ".join(_f(r.get(f"time_all_p{q}_s", float("nan"))) for q in (50, 95, 99))]
            for s, t in keys for r in main if (r["set"], r["task"]) == (s, t)]
    lines += _table(["Test set", "Task", "Method", "Tasks", "Published & successful (%) ↑", "Success (%)",
                     "Solving time (s) ↓", "Median time (s)", "Every plan p50 / p95 / p99 (s)"], body)
    lines += _path_table(main)
    lines += ["## Table III: physical metrics", "",
              "Over the trajectories each method returned. Collision rate: scene or self-collision (scene / self "
              "apart). Depths: each colliding trajectory's deepest scene penetration, average and median over the "
              "colliding trajectories. SPARC: averages (nearer 0 is smoother). Smooth: both SPARC values ≥ the "
              "threshold (our definition; the paper's literal `< -1.6` rate is in results.csv as smooth_paper_pct). "
              "Step viol.: a per-waypoint velocity check beyond the paper's metrics.", ""]
    body = [[SET_TITLES.get(s, s), TASK_TITLES.get(t, t), r["label"], _f(r["collision_pct"]),
             f"{_f(r['scene_collision_pct'])} / {_f(r['self_collision_pct'])}", _f(r["depth_mean_cm"]),
             _f(r["depth_median_cm"]), _f(r["config_sparc"]), _f(r["ee_sparc"]), _f(r["smooth_pct"]),
             _f(r["joint_violation_pct"]), _f(r["step_violation_pct"])]
            for s, t in keys for r in main if (r["set"], r["task"]) == (s, t)]
    lines += _table(["Test set", "Task", "Method", "Coll. rate (%)", "Scene / self (%)", "Avg. coll. depth (cm)",
                     "Med. coll. depth (cm)", "Avg. config SPARC", "Avg. end-eff. SPARC", "Smooth (%)",
                     "Joint viol. (%)", "Step viol. (%)"], body)
    lines += _category_tables(rows)
    lines += _langevin_table(main)
    lines += ["## End-effector paths and final errors (Fig. 9, Fig. 11)", "",
              "Path lengths of the successful plans (mean ± std) and the median ratio to the expert's path on the same "
              "tasks. Final errors (medians over returned trajectories): goal reaching, to the goal pose; grasping, to "
              "the nearest candidate grasp; placement, the object's horizontal centre distance to the target area and "
              "its tilt.", ""]
    body = [[SET_TITLES.get(s, s), TASK_TITLES.get(t, t), r["label"], _pm(r["ee_path_m_mean"], r["ee_path_m_std"]),
             _f(r["path_ratio_m_median"]), _pm(r["ee_path_deg_mean"], r["ee_path_deg_std"], 1), _f(r["path_ratio_deg_median"]),
             _f(r["position_error_median_m"] * 100 if math.isfinite(r["position_error_median_m"]) else float("nan")),
             _f(r["orientation_error_median_deg"], 1)]
            for s, t in keys for r in main if (r["set"], r["task"]) == (s, t)]
    lines += _table(["Test set", "Task", "Method", "EE path (m)", "× expert", "EE path (deg)", "× expert",
                     "Med. position error (cm)", "Med. orientation error (deg)"], body)
    return lines


def _path_table(main: list[dict]) -> list[str]:
    """The planner's published plans by the path that made them (sampled, repaired, fallback)."""
    rs = [r for r in main if math.isfinite(r.get("path_sampled_pct", float("nan")))]
    if not rs:
        return []
    lines = ["**Planner paths.** Published plans (% of tasks) and the share of them each path of the planner made: "
             "sampled (a sampled candidate passed), repaired (a failing candidate polished again), fallback (the "
             "classical planner).", ""]
    body = [[SET_TITLES.get(r["set"], r["set"]), TASK_TITLES.get(r["task"], r["task"]), r["label"], _f(r["published_pct"]),
             _f(r["path_sampled_pct"]), _f(r["path_repaired_pct"]), _f(r["path_fallback_pct"])] for r in rs]
    return lines + _table(["Test set", "Task", "Method", "Published (%)", "Sampled (%)", "Repaired (%)", "Fallback (%)"],
                          body)


def _category_tables(rows: list[dict]) -> list[str]:
    cat_rows = [r for r in rows if r["task"] in ("grasp", "place")]
    if not cat_rows:
        return []
    lines = ["## Table IV: success (%) per object category", "",
             "Published & successful, with the success of every returned trajectory (published or not) in "
             "parentheses.", ""]
    for s, t in dict.fromkeys((r["set"], r["task"]) for r in cat_rows):
        rs = [r for r in cat_rows if (r["set"], r["task"]) == (s, t)]
        cats = sorted({r["category"] for r in rs if r["category"] != "all"})
        methods = list(dict.fromkeys(r["method"] for r in rs))
        get = {(r["method"], r["category"]): r for r in rs}
        counts = {c: get[(methods[0], c)]["n"] if (methods[0], c) in get else 0 for c in cats}
        lines += [f"**{SET_TITLES.get(s, s)}, {TASK_TITLES.get(t, t)}** (tasks per category in the header)", ""]
        body = [[label(m)] + [f"{_f(get[(m, c)]['published_success_pct'])} ({_f(get[(m, c)]['success_pct'])})"
                              if (m, c) in get else "—" for c in ["all", *cats]] for m in methods]
        lines += _table(["Method", "All"] + [f"{c} ({counts[c]})" for c in cats], body)
    return lines


def _langevin_table(main: list[dict]) -> list[str]:
    rs = [r for r in main if r["method"].startswith("langevin-") or r["method"] == "guided"]
    if not any(r["method"].startswith("langevin-") for r in rs):
        return []
    lines = ["## Table V: with and without the learned diffusion prior", "",
             "Langevin sampling on the same costs and energies (Eq. 18) from noise, without the diffusion model, "
             "against M2Diffuser (T = 50 denoising steps with guidance). Collision depth: average over colliding "
             "trajectories (cm).", ""]
    body = []
    for r in rs:
        steps = r["method"].split("-")[1] if r["method"].startswith("langevin-") else "50"
        prior = "✗" if r["method"].startswith("langevin-") else "✓"
        body.append([SET_TITLES.get(r["set"], r["set"]), TASK_TITLES.get(r["task"], r["task"]), prior, steps, f"{r['n']}",
                     _f(r["published_success_pct"]), _f(r["success_pct"]), _f(r["depth_mean_cm"]), _f(r["collision_pct"]),
                     _f(r["time_all_mean_s"])])
    return lines + _table(["Test set", "Task", "Diffusion prior", "Iterative steps", "Tasks", "Published & succ. (%)",
                           "Succ. rate (%)", "Coll. depth (cm)", "Coll. rate (%)", "Time per plan (s)"], body)


def cost_table(rows: list[dict], records: list[dict]) -> list[str]:
    """Seconds per task per method of this run (planning + metrics), and case building."""
    main = [r for r in rows if r["category"] == "all"]
    build = [r.get("build_s") for r in records if r.get("build_s") is not None]
    lines = ["## Cost of this run", "",
             f"Building a case (scan, observation, ground truth): {_f(float(np.mean(build)) if build else float('nan'))} s "
             "on average (layout geometry is cached across consecutive tasks).", ""]
    body = [[r["set"], r["task"], r["label"], f"{r['n']}", _f(r["eval_wall_mean_s"])] for r in main]
    return lines + _table(["Set", "Task", "Method", "Tasks", "Wall s / task (plan + metrics)"], body)


# ----------------------------------------------------------------------------------------- plots
def plot(records: list[dict], out: Path) -> list[Path]:
    """Final error distributions per method (Fig. 9), success per object category, end-effector
    path curves (Fig. 11); one PNG of each per test set. Returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files = []
    methods = method_order(records)
    for s in _order(records, "set", SETS):
        rs = [r for r in records if r["set"] == s and r.get("metrics")]
        if not rs:
            continue
        panels = [("goal", "final_position_error_m", 100.0, "goal reaching: position error (cm)"),
                  ("goal", "final_orientation_error_deg", 1.0, "goal reaching: orientation error (deg)"),
                  ("grasp", "gripper_object_distance_m", 100.0, "grasping: min. gripper-object distance (cm)"),
                  ("place", "center_distance_m", 100.0, "placement: object-to-area centre distance (cm)")]
        panels = [p for p in panels if any(r["task"] == p[0] for r in rs)]
        if panels:
            fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.6), squeeze=False)
            for ax, (task, key, scale, title) in zip(axes[0], panels):
                data, names = [], []
                for m in methods:
                    v = [r["metrics"][key] * scale for r in rs if r["task"] == task and r["method"] == m and key in r["metrics"]]
                    if v:
                        data.append(v)
                        names.append(label(m).replace(" (", "\n("))
                if data:
                    ax.boxplot(data, showfliers=True, flierprops={"markersize": 2})
                    ax.set_xticks(range(1, len(names) + 1), names, fontsize=7, rotation=30)
                ax.set_title(title, fontsize=9)
                ax.grid(axis="y", alpha=0.3)
            fig.suptitle(f"{SET_TITLES.get(s, s)}: final errors per method")
            fig.tight_layout()
            files.append(out / f"final_errors_{s}.png")
            fig.savefig(files[-1], dpi=120)
            plt.close(fig)
        files += _category_plot(plt, [r for r in records if r["set"] == s], methods, out / f"success_by_category_{s}.png", s)
        files += _path_plot(plt, rs, methods, out / f"ee_path_{s}.png", s)
    return files


def _category_plot(plt, rs, methods, path: Path, s: str) -> list[Path]:
    tasks = [t for t in ("grasp", "place") if any(r["task"] == t for r in rs)]
    if not tasks:
        return []
    fig, axes = plt.subplots(len(tasks), 1, figsize=(10, 3.2 * len(tasks)), squeeze=False)
    for ax, t in zip(axes[:, 0], tasks):
        cats = sorted({r["category"] for r in rs if r["task"] == t})
        ms = [m for m in methods if any(r["task"] == t and r["method"] == m for r in rs)]
        width = 0.8 / max(1, len(ms))
        for k, m in enumerate(ms):
            vals = []
            for c in cats:
                sel = [r for r in rs if r["task"] == t and r["method"] == m and r["category"] == c]
                vals.append(100.0 * sum(map(published_success, sel)) / max(1, len(sel)))
            ax.bar(np.arange(len(cats)) + (k - (len(ms) - 1) / 2) * width, vals, width, label=label(m))
        ax.set_xticks(range(len(cats)), cats, fontsize=8)
        ax.set_ylabel("published & successful (%)")
        ax.set_ylim(0, 100)
        ax.set_title(f"{TASK_TITLES[t]}: success per object category", fontsize=10)
        ax.legend(fontsize=7, ncol=3)
        ax.grid(axis="y", alpha=0.3)
    fig.suptitle(SET_TITLES.get(s, s))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def _path_plot(plt, rs, methods, path: Path, s: str) -> list[Path]:
    rs = [r for r in rs if r["task"] == "goal" and r["metrics"]["success"] and "ee_path_m_curve" in r["metrics"]]
    if not rs:
        return []
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for m in methods:
        sel = [r for r in rs if r["method"] == m]
        if not sel:
            continue
        for ax, key in zip(axes, ("ee_path_m_curve", "ee_path_deg_curve")):
            c = np.asarray([r["metrics"][key] for r in sel])
            x = np.linspace(0, 1, c.shape[1])
            ax.plot(x, c.mean(0), label=f"{label(m)} ({len(sel)})")
            ax.fill_between(x, c.mean(0) - c.std(0), c.mean(0) + c.std(0), alpha=0.15)
    axes[0].set_ylabel("end-effector position path (m)")
    axes[1].set_ylabel("end-effector orientation path (deg)")
    for ax in axes:
        ax.set_xlabel("normalised planning step")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(f"{SET_TITLES.get(s, s)}: goal reaching, successful plans (mean ± std)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return [path]


def write_report(records: list[dict], out: str | Path, header: list[str] | None = None, plots: bool = True) -> Path:
    """results.md + results.csv (+ PNGs) and failures.md + failures.json in ``out``; returns the path of results.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    rows = summarize(records)
    write_csv(rows, out / "results.csv")
    files = plot(records, out) if plots and records else []
    from .breakdown import write_breakdown

    write_breakdown(records, out)
    lines = ["# M2Diffuser benchmark results", ""] + (header or []) + [
        "- Where the failures are (reason, body part, support furniture, waypoint): [failures.md](failures.md)", ""]
    lines += tables(rows) + cost_table(rows, records)
    from ..physics.report import has_physics, physics_tables

    if has_physics(records):
        lines += physics_tables(records, SET_TITLES, TASK_TITLES)
    if files:
        lines += ["## Plots", ""] + [f"![{f.stem}]({f.name})" for f in files] + [""]
    errors = [r for r in records if r.get("error")]
    if errors:
        lines += ["## Errors", "", f"{len(errors)} method runs raised (counted as failures):", ""]
        lines += [f"- {r['case_id']} {r['method']}: {r['error']}" for r in errors[:50]] + [""]
    (out / "results.md").write_text("\n".join(lines))
    return out / "results.md"
