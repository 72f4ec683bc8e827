"""MotionPlanner: the library's front door — plan(task, observation, q0) -> PlanResult.

Scene encoding once per plan, N candidates sampled in parallel (guided, unguided, or Langevin
without the learned prior), every candidate checked and ranked (valid first, then total cost).
No rclpy here; one lock makes ``plan`` safe to call from any executor thread.
"""

from __future__ import annotations

import dataclasses
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..diffusion.checkpoint import load_checkpoint
from ..diffusion.model import DiffusionModel
from ..grasping.checkpoint import cached_grasp_energy
from ..guidance.config import GuidanceConfig
from ..guidance.objective import evaluate_terms
from ..guidance.sampler import CostGuidance, LangevinConfig, langevin_sample
from ..resources import resolve_checkpoint
from ..robot import DOF, RobotModel
from ..robot.geometry import to_world_frame
from ..scene.labels import SEGMENT_FOR_TASK_TYPE, SEGMENT_NAMES
from .fallback import FallbackConfig, plan_b
from .polish import PolishConfig, polish
from .result import PlanResult
from .route import RouteConfig, seed_along_route
from .validity import ObstacleTrees, ValidityConfig, check_candidates, exact_violation

METHODS = ("guided", "unguided", "langevin")


@dataclass(frozen=True)
class PlannerConfig:
    """num_candidates: trajectories sampled in parallel. method: guided | unguided | langevin.
    start: where the denoising starts ("noise": N(0, I) as in the paper; "q0": the forward-diffused
    trajectory resting at q0, see diffusion.sampler.sample). polish: trajectory optimisation after
    sampling (planner.polish; ``enabled: false`` gives the sampler's output as is). seed: used when
    plan() gets none. threads: torch intra-op threads (0: leave torch's default); the default 2 uses both
    cores of the 2-core target CPU: the network's matmuls run ~1.3x faster, the op-bound guidance and
    polish neither gain nor lose. Use 1 when several planners share the CPU (the eval runs two processes).
    denoising_steps: network steps of a plan (0: every one of the T timesteps, the paper's DDPM; fewer: DDIM over
    an evenly spaced subsequence, diffusion.sampler). ddim_eta: DDIM's noise (0: deterministic given the seed).
    enough_valid: when at least this many sampled candidates are already valid, the polish is skipped, and
    otherwise only the invalid ones are polished (0: every candidate is polished). time_budget_s: a plan that has
    used this much time skips what is left of the polish and returns the best valid candidate so far, or a
    refusal that says the budget ran out (0: no budget). route: the base route on the scan's floor map, along
    which a share of the sampled candidates is re-laid before the polish (planner/route.py). fallback: plan B when no sampled candidate is valid
    (planner/fallback.py: repair, then OMPL RRTConnect in the scan; ``repair: false, rrt: false`` turns it off)."""

    num_candidates: int = 16
    method: str = "guided"
    start: str = "q0"
    seed: int = 0
    device: str = "cpu"
    threads: int = 2
    denoising_steps: int = 10
    ddim_eta: float = 0.0
    enough_valid: int = 0
    time_budget_s: float = 0.0
    guidance: GuidanceConfig = field(default_factory=GuidanceConfig)
    polish: PolishConfig = field(default_factory=PolishConfig)
    validity: ValidityConfig = field(default_factory=ValidityConfig)
    route: RouteConfig = field(default_factory=RouteConfig)
    fallback: FallbackConfig = field(default_factory=FallbackConfig)
    langevin: LangevinConfig = field(default_factory=LangevinConfig)

    def __post_init__(self):
        if self.num_candidates < 1:
            raise ValueError(f"num_candidates must be >= 1, got {self.num_candidates}")
        if self.start not in ("noise", "q0"):
            raise ValueError(f"start must be 'noise' or 'q0', got {self.start!r}")
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, got {self.method!r}")
        if self.enough_valid < 0 or self.time_budget_s < 0:
            raise ValueError(f"enough_valid and time_budget_s must be >= 0, got {self.enough_valid}, {self.time_budget_s}")
        if self.denoising_steps < 0 or not 0.0 <= self.ddim_eta <= 1.0:
            raise ValueError(f"denoising_steps must be >= 0 and ddim_eta in [0, 1], got {self.denoising_steps}, "
                             f"{self.ddim_eta}")


def with_grasp_energy_network(config: PlannerConfig) -> PlannerConfig:
    """``config`` with the learned grasp energy's network loaded (once per process) when the guidance uses it."""
    term = config.guidance.learned_grasp
    if config.guidance.grasp_energy != "learned" or term.network is not None:
        return config
    net = cached_grasp_energy(str(resolve_checkpoint(term.checkpoint)))
    return dataclasses.replace(config, guidance=dataclasses.replace(config.guidance, learned_grasp=term.with_network(net)))


class MotionPlanner:
    """Plans whole-body trajectories for a GoalTask / GraspTask / PlaceTask in a SceneObservation."""

    def __init__(self, model: DiffusionModel | None, robot: RobotModel | None = None, config: PlannerConfig | None = None):
        self.config = with_grasp_energy_network(config or PlannerConfig())
        if model is None and self.config.method != "langevin":
            raise ValueError(f"method {self.config.method!r} needs a diffusion model")
        self.device = torch.device(self.config.device)
        self.model = model.to(self.device).eval() if model is not None else None
        self.robot = robot or RobotModel()
        self._lock = threading.Lock()
        if self.config.threads:
            torch.set_num_threads(self.config.threads)

    @classmethod
    def from_checkpoint(cls, path: str | Path, config: PlannerConfig | None = None, robot: RobotModel | None = None) -> MotionPlanner:
        """Load the diffusion model once (a mismatched checkpoint raises CheckpointMismatchError)."""
        config = config or PlannerConfig()
        return cls(load_checkpoint(path, device=config.device), robot, config)

    def with_method(self, method: str) -> MotionPlanner:
        """The same model and robot with another sampling method (for comparisons)."""
        return MotionPlanner(self.model, self.robot, dataclasses.replace(self.config, method=method))

    # ------------------------------------------------------------------ planning
    def _check_inputs(self, task, observation, q0) -> torch.Tensor:
        q0 = torch.as_tensor(np.asarray(q0, dtype=np.float32), device=self.device)
        if q0.shape != (DOF,) or not torch.isfinite(q0).all():
            raise ValueError(f"q0 must be a finite ({DOF},) configuration, got shape {tuple(q0.shape)}")
        if q0[:3].abs().max() > 1e-6:
            raise ValueError(f"q0 must be robot-centric (base joints 0, 0, 0), got base {q0[:3].tolist()}")
        expected = SEGMENT_FOR_TASK_TYPE[task.type]
        got = int(observation.model_segments[-1])
        if got != expected:
            raise ValueError(f"{type(task).__name__} needs {SEGMENT_NAMES[expected]} task points in the observation, "
                             f"but its task points are {SEGMENT_NAMES.get(got, got)}")
        return q0

    def plan(self, task, observation, q0, seed: int | None = None) -> PlanResult:
        """Sample, check and rank candidates; the best one is returned with everyone's diagnostics."""
        with self._lock:
            return self._plan(task, observation, q0, self.config.seed if seed is None else int(seed))

    def _plan(self, task, observation, q0, seed: int) -> PlanResult:
        cfg = self.config
        q0 = self._check_inputs(task, observation, q0)
        timings: dict[str, float] = {}
        start = time.perf_counter()
        generator = torch.Generator(device=self.device).manual_seed(seed)
        guidance_seconds = 0.0
        if cfg.method == "langevin":
            timings["scene_encoding"] = 0.0
            t0 = time.perf_counter()
            trajs = langevin_sample(self.robot, self.model_normalizer(), observation, task, q0, cfg.num_candidates,
                                    self.horizon, cfg.guidance, cfg.langevin, generator)
            guidance_seconds = time.perf_counter() - t0
            timings["denoising"] = 0.0
        else:
            t0 = time.perf_counter()
            with torch.no_grad():
                points = torch.as_tensor(observation.model_points, device=self.device).float()
                segments = torch.as_tensor(observation.model_segments, device=self.device).long()
                scene = self.model.encode_scene(points, segments)
            timings["scene_encoding"] = time.perf_counter() - t0
            hook = CostGuidance(cfg.guidance, self.robot, observation, task) if cfg.method == "guided" else None
            t1 = time.perf_counter()
            trajs = self.model.sample(scene, q0, cfg.num_candidates, generator=generator, guidance=hook,
                                      refine_steps=cfg.guidance.refine_steps if hook else 0, start=cfg.start,
                                      steps=cfg.denoising_steps or None, eta=cfg.ddim_eta)[0]
            guidance_seconds = hook.seconds if hook else 0.0
            timings["denoising"] = time.perf_counter() - t1 - guidance_seconds
        timings["guidance"] = guidance_seconds
        t_route = time.perf_counter()
        trajs, _, route_note = seed_along_route(self.robot, trajs, observation, cfg.route)
        timings["route"] = time.perf_counter() - t_route
        t_polish = time.perf_counter()
        trajs, diagnostics, reports, note = self._polish(trajs, observation, task, start)
        note = "; ".join(n for n in (route_note, note) if n)
        timings["polish"] = time.perf_counter() - t_polish
        t2 = time.perf_counter()
        if reports is None:
            reports = check_candidates(self.robot, trajs, observation, task, cfg.validity)
        per_candidate = self._costs(trajs, observation, task, diagnostics)
        trees = ObstacleTrees(observation, task)
        order = self._confirmed_order(trajs, reports, per_candidate, observation, task, trees)
        timings["selection"] = time.perf_counter() - t2
        path, plan_b_notes = ("sampled" if reports[order[0]].valid else ""), []
        if not path and (cfg.fallback.repair or cfg.fallback.rrt):
            t3 = time.perf_counter()
            outcome = plan_b(self.robot, cfg.guidance, cfg.polish, cfg.fallback, trajs, reports,
                             [c["total"] for c in per_candidate], observation, task, cfg.validity, seed, trees)
            plan_b_notes = outcome.notes
            if outcome.trajectories is not None:
                offset = len(reports)
                for k, report in enumerate(outcome.reports):
                    report.index = offset + k
                per_candidate += self._costs(outcome.trajectories, observation, task, {})
                trajs = torch.cat([trajs, outcome.trajectories.to(trajs.dtype)])
                reports = reports + outcome.reports
                order = self._confirmed_order(trajs, reports, per_candidate, observation, task, trees)
            path = outcome.path if reports[order[0]].valid else ""
            timings["plan_b"] = time.perf_counter() - t3
        best = order[0]
        timings["total"] = time.perf_counter() - start
        traj = trajs[best].detach().double().cpu().numpy()
        traj[0] = q0.double().cpu().numpy()
        pose = observation.base_pose
        return PlanResult(
            note=note,
            success=reports[best].valid,
            trajectory=traj,
            world_trajectory=to_world_frame(traj, (pose.x, pose.y, pose.yaw)),
            costs=per_candidate[best],
            candidates=reports,
            best=best,
            timings=timings,
            method=cfg.method,
            seed=seed,
            all_trajectories=trajs.detach().double().cpu().numpy(),
            candidate_costs=per_candidate,
            path=path,
            plan_b_notes=plan_b_notes,
        )

    def _confirmed_order(self, trajs: torch.Tensor, reports, per_candidate, observation, task,
                         trees: ObstacleTrees) -> list[int]:
        """Candidates ranked valid first, then by cost, after the best valid ones are checked against the scan's
        points themselves (``exact_violation``) until one passes; those that fail get that violation."""
        def rank():
            return sorted(range(len(reports)), key=lambda b: (not reports[b].valid, per_candidate[b]["total"]))

        for b in rank():
            if not reports[b].valid:
                break
            violation = exact_violation(self.robot, trajs[b], observation, task, self.config.validity, trees)
            if violation is None:
                break
            reports[b].violations.append(violation)
        return rank()

    def _costs(self, trajs: torch.Tensor, observation, task, diagnostics: dict) -> list[dict[str, float]]:
        """Per candidate of trajs (B, H, 10): the weighted total and each guidance term's value."""
        with torch.no_grad():
            total, values = evaluate_terms(self.config.guidance.terms_for(task.type), self.robot, trajs, observation, task,
                                           self.config.guidance.surface_points)
        return [{"total": float(total[b]), **{n: float(v.value[b]) for n, v in values.items()},
                 **{n: float(v[b]) for n, v in diagnostics.items()}} for b in range(trajs.shape[0])]

    def _polish(self, trajs: torch.Tensor, observation, task, start: float):
        """(trajectories, diagnostics, reports or None, note): the polish of the sampled candidates, skipped when
        ``enough_valid`` of them are valid already or the time budget is spent, and then only of the invalid ones."""
        cfg = self.config
        if not cfg.polish.enabled:
            return trajs, {}, None, ""
        if cfg.time_budget_s and time.perf_counter() - start >= cfg.time_budget_s:
            return trajs, {}, None, f"time budget {cfg.time_budget_s:g} s spent before the polish"
        if not cfg.enough_valid:
            polished, diagnostics = polish(self.robot, cfg.guidance, cfg.polish, trajs, observation, task)
            return polished, diagnostics, None, ""
        reports = check_candidates(self.robot, trajs, observation, task, cfg.validity)
        invalid = [b for b, r in enumerate(reports) if not r.valid]
        if len(reports) - len(invalid) >= cfg.enough_valid or not invalid:
            return trajs, {}, reports, f"{len(reports) - len(invalid)} sampled candidates valid: no polish"
        index = torch.as_tensor(invalid, device=trajs.device)
        polished, _ = polish(self.robot, cfg.guidance, cfg.polish, trajs[index], observation, task)
        trajs = trajs.clone()
        trajs[index] = polished.to(trajs.dtype)
        for b, report in zip(invalid, check_candidates(self.robot, polished, observation, task, cfg.validity)):
            reports[b] = report
        return trajs, {}, reports, f"{len(invalid)} of {len(reports)} candidates polished"

    # ------------------------------------------------------------------ helpers
    @property
    def horizon(self) -> int:
        return self.model.horizon if self.model is not None else 50

    def model_normalizer(self):
        if self.model is not None:
            return self.model.normalizer
        from ..diffusion.schedule import JointNormalizer

        return JointNormalizer()
