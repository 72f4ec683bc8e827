"""φ = −(e + Σ λ_i c_i) of Eq. 6 evaluated on a trajectory batch, with per-term diagnostics."""

from __future__ import annotations

import torch

from ..robot import RobotModel
from .state import TrajectoryKinematics
from .terms import TermValue


def evaluate_terms(terms, robot: RobotModel, q: torch.Tensor, observation, task, surface_points: int,
                   step_index: int | None = None) -> tuple[torch.Tensor, dict[str, TermValue]]:
    """Weighted total cost (B,) = e + Σ λ_i c_i of the terms active at ``step_index`` (None: all).

    q: (B, H, 10) joint units. FK is computed once and shared by every term.
    """
    kin = TrajectoryKinematics.compute(robot, q, surface_points)
    kin.cached("step_index", lambda: step_index)  # the denoising index, for noise-conditioned terms (learned grasp energy)
    total = q.new_zeros(q.shape[0])
    values: dict[str, TermValue] = {}
    for term in terms:
        if term.weight == 0 or (step_index is not None and step_index >= term.active_below):
            continue
        value = term(kin, observation, task)
        values[term.name] = value
        total = total + term.weight * value.value
    return total, values
