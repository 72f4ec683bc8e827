"""The compared methods behind one interface: ``method.run(case, seed) -> MethodOutput``.

- ``expert``: the dataset's expert trajectory (the data package's VKC-style optimizer).
- ``guided`` / ``unguided``: M2Diffuser with / without the optimization (MotionPlanner), followed by
  the planner's polish (planner/polish.py, our addition); ``guided-raw`` / ``unguided-raw``: the paper's
  method as published: without the polish, and with the paper's T-step DDPM whatever the planner's
  ``denoising_steps`` (config/planner_paper.yaml is the same for the node).
- ``guided-learned`` / ``guided-learned-raw``: ``guided`` / ``guided-raw`` with the learned grasp energy
  (guidance.grasp_energy: learned, models/grasp_energy) in place of the analytic one.
- ``langevin-K``: Langevin sampling on the same costs without the learned prior, K steps (Table V).
- ``ompl`` / ``ompl-gt``: RRTConnect + simplification to the expert's goal configuration (goal
  reaching only) on the planner's scan collision model / on the ground truth (an upper bound).

Every method gets the same case and the same seed; solve time is the method's own wall time.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..resources import DEFAULT_CHECKPOINT, resolve_checkpoint
from ..robot import RobotModel
from .collision import scan_collision_model
from .config import EvalConfig

LABELS = {"expert": "Expert", "guided": "M2Diffuser (w/ opt.) + polish", "unguided": "M2Diffuser (w/o opt.) + polish",
          "guided-raw": "M2Diffuser (w/ opt.)", "unguided-raw": "M2Diffuser (w/o opt.)",
          "guided-learned": "M2Diffuser (w/ opt., learned grasp energy) + polish",
          "guided-learned-raw": "M2Diffuser (w/ opt., learned grasp energy)",
          "ompl": "OMPL RRTConnect (scan)", "ompl-gt": "OMPL RRTConnect (ground truth)"}
DIFFUSER = ("guided", "unguided", "guided-raw", "unguided-raw", "guided-learned", "guided-learned-raw")


def label(name: str) -> str:
    """Table label of a method name (langevin-K -> "Langevin w/o prior (K steps)")."""
    if name.startswith("langevin-"):
        return f"Langevin w/o prior ({name.split('-', 1)[1]} steps)"
    return LABELS.get(name, name)


@dataclass
class MethodOutput:
    """trajectory (H, 10) or None (no plan); solve_time_s (None: not measured); info: diagnostics."""

    trajectory: np.ndarray | None
    solve_time_s: float | None
    info: dict = field(default_factory=dict)


class ExpertMethod:
    name = "expert"
    tasks = ("goal", "grasp", "place")

    def run(self, case, seed: int) -> MethodOutput:
        if case.expert is None:
            return MethodOutput(None, None, {"status": "no expert trajectory for this case"})
        return MethodOutput(np.asarray(case.expert, np.float64), None, {"status": "dataset"})


class PlannerMethod:
    """A MotionPlanner (guided, unguided or langevin) run on the case's task and observation.

    info: planner_valid (PlanResult.success: the node would publish the plan), path (which planner
    path made it: "sampled", "repaired", "fallback"; "" when refused), plan_b_notes (what plan B
    tried and why it failed), the candidates and timings."""

    tasks = ("goal", "grasp", "place")

    def __init__(self, name: str, planner):
        self.name, self.planner = name, planner

    def run(self, case, seed: int) -> MethodOutput:
        result = self.planner.plan(case.task, case.observation, case.q0, seed=seed)
        info = {"planner_valid": bool(result.success), "candidates_valid": int(result.num_valid),
                "candidates": len(result.candidates), "reason": result.reason,
                "path": str(getattr(result, "path", "sampled" if result.success else "") or ""),
                "plan_b_notes": list(getattr(result, "plan_b_notes", [])),
                "timings": {k: round(float(v), 4) for k, v in result.timings.items()}}
        return MethodOutput(np.asarray(result.trajectory, np.float64), float(result.timings["total"]), info)


class OMPLMethod:
    """OMPL RRTConnect to the expert's goal configuration. ``ground_truth`` False (method ``ompl``):
    the planner's collision model (scan SDF, its points and tolerance); True (``ompl-gt``): the
    evaluation's ground truth with the metrics' points and tolerance."""

    tasks = ("goal",)

    def __init__(self, robot: RobotModel, config: EvalConfig, validity, ground_truth: bool = False):
        from .ompl_baseline import OMPLPlanner

        self.robot, self.config, self.validity, self.ground_truth = robot, config, validity, ground_truth
        self.name = "ompl-gt" if ground_truth else "ompl"
        self.planner = OMPLPlanner(robot, config.ompl)

    def checker(self, case):
        from .ompl_baseline import ConfigurationChecker

        cfg, metrics = self.config.ompl, self.config.metrics
        if self.ground_truth:
            tol = metrics.collision_tolerance if cfg.collision_tolerance is None else cfg.collision_tolerance
            return ConfigurationChecker(self.robot, case.collision, cfg.surface_points or metrics.surface_points, tol,
                                        cfg.self_collision_tolerance)
        tol = self.validity.collision_tolerance if cfg.collision_tolerance is None else cfg.collision_tolerance
        return ConfigurationChecker(self.robot, scan_collision_model(case.observation, self.validity.floor_height),
                                    cfg.surface_points or self.validity.surface_points, tol, cfg.self_collision_tolerance)

    def run(self, case, seed: int) -> MethodOutput:
        goal = case.goal_configuration
        if goal is None:
            return MethodOutput(None, None, {"status": "no expert goal configuration"})
        t0 = time.perf_counter()
        result = self.planner.plan(case.q0, goal, self.checker(case), seed)
        elapsed = time.perf_counter() - t0
        info = {"status": result.status, "planning_s": round(result.planning_s, 4), "simplify_s": round(result.simplify_s, 4),
                "states_checked": result.states_checked, "collision": "ground_truth" if self.ground_truth else "scan"}
        return MethodOutput(result.trajectory, elapsed, info)


def expand(names: list[str], langevin_steps: tuple[int, ...]) -> list[str]:
    """Method names with "langevin" expanded to one "langevin-K" per step count; validated."""
    out: list[str] = []
    for n in names:
        n = n.strip()
        if not n:
            continue
        if n == "langevin":
            out += [f"langevin-{k}" for k in langevin_steps]
        elif n in LABELS or (n.startswith("langevin-") and n.split("-", 1)[1].isdigit() and int(n.split("-", 1)[1]) > 0):
            out.append(n)
        else:
            raise ValueError(f"unknown method {n!r}; known: expert, guided, unguided, guided-raw, unguided-raw, langevin, langevin-<steps>, ompl, ompl-gt")
    return list(dict.fromkeys(out))


def build_methods(names: list[str], config: EvalConfig, planner_config, robot: RobotModel,
                  checkpoint: str | Path | None = None, model=None) -> list:
    """Instantiate the named methods. guided/unguided need a checkpoint (or ``model``); the expert,
    Langevin and OMPL run without one."""
    from ..planner import MotionPlanner

    if any(n in DIFFUSER for n in names) and model is None:
        try:
            path = resolve_checkpoint(checkpoint or DEFAULT_CHECKPOINT)
        except FileNotFoundError:
            path = Path(checkpoint or DEFAULT_CHECKPOINT)
        if not (path / "model.safetensors").is_file():
            raise FileNotFoundError(f"methods {[n for n in names if n in DIFFUSER]} need a trained checkpoint: none at {path} "
                                    "(pass --checkpoint DIR, or run only expert,langevin,ompl)")
        from ..diffusion.checkpoint import load_checkpoint

        model = load_checkpoint(path, device=planner_config.device)
    methods = []
    for n in names:
        if n == "expert":
            methods.append(ExpertMethod())
        elif n in DIFFUSER:  # "-raw": without the polish; "guided-learned": the learned grasp energy (issue 7)
            learned = n.startswith("guided-learned")
            polish = replace(planner_config.polish, enabled=False) if n.endswith("-raw") else planner_config.polish
            guidance = replace(planner_config.guidance, grasp_energy="learned") if learned else planner_config.guidance
            cfg = replace(planner_config, method="guided" if learned else n.removesuffix("-raw"), guidance=guidance, polish=polish)
            if n.endswith("-raw"):  # the paper's method alone: no plan B either
                cfg = replace(cfg, denoising_steps=0, route=replace(cfg.route, enabled=False),
                              fallback=replace(cfg.fallback, repair=False, rrt=False))
            methods.append(PlannerMethod(n, MotionPlanner(model, robot, cfg)))
        elif n.startswith("langevin-"):
            steps = int(n.split("-", 1)[1])
            cfg = replace(planner_config, method="langevin", langevin=replace(planner_config.langevin, steps=steps),
                          fallback=replace(planner_config.fallback, repair=False, rrt=False))
            methods.append(PlannerMethod(n, MotionPlanner(model, robot, cfg)))
        elif n in ("ompl", "ompl-gt"):
            methods.append(OMPLMethod(robot, config, planner_config.validity, ground_truth=n == "ompl-gt"))
    return methods
