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
    return weighted_total(terms, TrajectoryKinematics.compute(robot, q, surface_points, step_index), observation, task)


def weighted_total(terms, kin: TrajectoryKinematics, observation, task) -> tuple[torch.Tensor, dict[str, TermValue]]:
    """evaluate_terms on given kinematics (callers that need more of the same FK, e.g. the TCP pose)."""
    total = kin.q.new_zeros(kin.q.shape[0])
    values: dict[str, TermValue] = {}
    for term in terms:
        if term.weight == 0 or (kin.step_index is not None and kin.step_index >= term.active_below):
            continue
        value = term(kin, observation, task)
        values[term.name] = value
        total = total + term.weight * value.value
    return total, values
