"""What a robot sees of one evaluated plan: was it published, did it succeed, which planner path
made it, and, if it did not succeed, the first reason why.

A record is one method's result on one case (runner.evaluate_case). It is *published* when the
method returned a trajectory and, for the planner methods, the planner's own validity check passed
(``info["planner_valid"]``, PlanResult.success: the node publishes exactly these). The expert's
trajectories and OMPL's solved paths (checked by its own collision model) count as published.
*Published success*: published and successful against the ground truth (``metrics["success"]``:
the physics verdict for grasping and placement when the run had ``--physics``).
"""

from __future__ import annotations

PATHS = ("sampled", "repaired", "fallback")
REASONS = ("refused", "collision", "joint_limits", "task", "physics", "error")
REASON_TITLES = {"refused": "refused (no valid candidate)", "collision": "published, colliding with the ground truth",
                 "joint_limits": "published, beyond joint limits", "task": "published, task check failed",
                 "physics": "published, physics failed", "error": "method raised"}


def is_planner(record: dict) -> bool:
    """Whether the record comes from a MotionPlanner (it reports the validity check's verdict)."""
    return "planner_valid" in (record.get("info") or {})


def published(record: dict) -> bool:
    """A trajectory came back and the planner's validity check (if any) passed."""
    return bool(record.get("metrics")) and bool((record.get("info") or {}).get("planner_valid", True))


def ground_truth_success(record: dict) -> bool:
    """Successful against the ground truth, published or not (the tables' ``success_pct``)."""
    return bool(record.get("metrics") and record["metrics"]["success"])


def published_success(record: dict) -> bool:
    """Published and successful against the ground truth (the tables' ``published_success_pct``)."""
    return published(record) and ground_truth_success(record)


def plan_path(record: dict) -> str:
    """Which planner path made a published plan: "sampled", "repaired" or "fallback"; "" when the plan
    was refused or the method is not the planner. Planner records without a path are "sampled"."""
    if not (published(record) and is_planner(record)):
        return ""
    return str(record["info"].get("path", "sampled") or "")


def failure_reason(record: dict) -> str:
    """The first reason a record is not a published success ("" when it is one), in REASONS order:
    the method raised; the plan was refused (or none came back); it collides with the ground truth
    (scene or self-collision); a joint is beyond its limits; the task check failed (the geometric
    one: with --physics, a plan whose final pose already fails it); the physics check failed where
    the geometric check passed."""
    if published_success(record):
        return ""
    if record.get("error"):
        return "error"
    if not published(record):
        return "refused"
    m = record["metrics"]
    if m.get("scene_collision") or m.get("self_collision"):
        return "collision"
    if m.get("joint_limit_violation"):
        return "joint_limits"
    if not m.get("geometric_task_ok", m.get("task_ok", False)):
        return "task"
    return "physics" if "physics" in m else "task"
