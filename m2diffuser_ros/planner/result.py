"""PlanResult: what MotionPlanner.plan returns (trajectories, costs, validity, timings)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .validity import CandidateReport


@dataclass
class PlanResult:
    """The best candidate and everything known about all of them.

    trajectory: (H, 10) robot-centric (base frame at the start of planning); world_trajectory:
    (H, 10) with the base joints in the world frame. costs: per-term values of the best candidate
    (unweighted) and "total" (weighted). candidates: one report per candidate, in sampling order;
    ``best`` indexes it; plan B's candidates follow the sampled ones. timings: seconds per phase
    (scene_encoding, denoising, guidance, polish, selection, plan_b, total). path: which stage made the
    plan: "sampled" (a sampled and polished candidate), "repaired" (plan B's second polish), "fallback"
    (plan B's RRTConnect), "" when none is valid. plan_b_notes: what each stage of plan B did, and why
    it failed. method: "guided", "unguided" or "langevin". note: what the planner skipped and why (the polish
    when enough sampled candidates were valid, or the time budget), empty when it ran everything.
    """

    success: bool
    trajectory: np.ndarray
    world_trajectory: np.ndarray
    costs: dict[str, float]
    candidates: list[CandidateReport]
    best: int
    timings: dict[str, float]
    method: str
    seed: int
    all_trajectories: np.ndarray = field(repr=False, default=None)
    candidate_costs: list[dict[str, float]] = field(repr=False, default_factory=list)
    note: str = ""
    path: str = ""
    plan_b_notes: list[str] = field(default_factory=list)

    @property
    def report(self) -> CandidateReport:
        return self.candidates[self.best]

    @property
    def num_valid(self) -> int:
        return sum(c.valid for c in self.candidates)

    @property
    def reason(self) -> str:
        """Why the best candidate failed (empty when it succeeded)."""
        return "" if self.success else self.report.reason()

    def summary(self) -> str:
        """One line: outcome, time, candidates valid, final task error (or the failure reason)."""
        err = ", ".join(f"{k}={v:.3f}" for k, v in self.report.task_error.items())
        head = "success" if self.success else f"failed: {self.reason}"
        note = f" ({self.note})" if self.note else ""
        path = f", {self.path} plan" if self.path else ""
        plan_b = f" | plan B: {'; '.join(self.plan_b_notes)}" if self.plan_b_notes else ""
        return (f"{head} | {self.method} plan in {self.timings.get('total', 0.0):.2f} s, "
                f"{self.num_valid}/{len(self.candidates)} candidates valid{note}{path} | {err}{plan_b}")
