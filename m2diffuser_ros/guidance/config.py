"""Guidance settings: which terms act, their weights, margins and schedule, and the update rule."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..tasks import TaskType
from .learned_grasp import LearnedGraspEnergy
from .terms import (
    AnalyticGraspEnergy,
    CollisionCost,
    FootprintCost,
    GoalEnergy,
    JointLimitCost,
    PlacementEnergy,
    SelfCollisionCost,
    SmoothnessCost,
    StepLimitCost,
)


@dataclass(frozen=True)
class GuidanceConfig:
    """The guided sampler of Alg. 2: τ_{t-1} ~ N(μ_t + s·Σ_t·clip(g), Σ_t), g = ∇ −(e + Σ λ_i c_i) at μ_t.

    inner_steps: guided updates per denoising step (the paper's code: 2). refine_steps: extra
    iterations at t = 0 (K, the paper's code: 20; fewer here, see active_below). grad_clip: elementwise clip of g in normalised
    units (0.1 in the paper's code). scale: s. scale_type: "variance" multiplies by Σ_t (Eq. 9);
    "constant" takes s·clip(g) regardless of t. min_variance: floor on Σ_t for the update, so
    the refinement iterations at t = 0 still move. surface_points: robot points per waypoint.
    grasp_energy: which grasp-task energy acts, "analytic" (nearest candidate) or "learned" (learned_grasp).
    """

    enabled: bool = True
    inner_steps: int = 1
    refine_steps: int = 5
    grad_clip: float = 1.0
    scale: float = 0.02
    scale_type: str = "constant"
    min_variance: float = 0.0
    surface_points: int = 64
    collision: CollisionCost = field(default_factory=lambda: CollisionCost(weight=1.0, margin=0.03, active_below=10))
    footprint: FootprintCost = field(default_factory=lambda: FootprintCost(weight=1.0, active_below=10))
    smoothness: SmoothnessCost = field(default_factory=lambda: SmoothnessCost(weight=2.0, active_below=10))
    joint_limits: JointLimitCost = field(default_factory=lambda: JointLimitCost(weight=10.0, active_below=10))
    step_limits: StepLimitCost = field(default_factory=lambda: StepLimitCost(weight=10.0, active_below=10))
    self_collision: SelfCollisionCost = field(default_factory=lambda: SelfCollisionCost(weight=10.0, active_below=5))
    goal: GoalEnergy = field(default_factory=lambda: GoalEnergy(weight=20.0, active_below=20))
    place: PlacementEnergy = field(default_factory=lambda: PlacementEnergy(weight=20.0, active_below=20))
    grasp: AnalyticGraspEnergy = field(default_factory=lambda: AnalyticGraspEnergy(weight=20.0, active_below=20))
    grasp_energy: str = "analytic"
    learned_grasp: LearnedGraspEnergy = field(default_factory=lambda: LearnedGraspEnergy(weight=1.0, active_below=20))

    def __post_init__(self):
        if self.inner_steps < 0 or self.refine_steps < 0:
            raise ValueError(f"inner_steps and refine_steps must be >= 0, got {self.inner_steps}, {self.refine_steps}")
        if self.grad_clip <= 0 or self.scale < 0:
            raise ValueError(f"grad_clip must be > 0 and scale >= 0, got {self.grad_clip}, {self.scale}")
        if self.scale_type not in ("variance", "constant"):
            raise ValueError(f"scale_type must be 'variance' or 'constant', got {self.scale_type!r}")
        if self.surface_points < 1:
            raise ValueError(f"surface_points must be >= 1, got {self.surface_points}")
        if self.grasp_energy not in ("analytic", "learned"):
            raise ValueError(f"grasp_energy must be 'analytic' or 'learned', got {self.grasp_energy!r}")
        for term in self.costs() + tuple(self.energies().values()) + (self.grasp, self.learned_grasp):
            if term.weight < 0:
                raise ValueError(f"{term.name}.weight must be >= 0, got {term.weight}")

    def costs(self) -> tuple:
        """Physical-constraint terms c_i (every task)."""
        return (self.collision, self.footprint, self.smoothness, self.joint_limits, self.step_limits, self.self_collision)

    def energies(self) -> dict[int, object]:
        """Task energy e per task type."""
        return {int(TaskType.GOAL): self.goal, int(TaskType.GRASP): self.learned_grasp if self.grasp_energy == "learned" else self.grasp,
                int(TaskType.PLACE): self.place}

    def terms_for(self, task_type: int) -> tuple:
        """All weighted terms acting for one task type, the energy last: it then takes the TCP pose from
        the costs' FK of the whole trajectory instead of a second FK of the last waypoint."""
        return self.costs() + (self.energies()[int(task_type)],)
