"""The obstacle and target distances of a batch of planning problems of one layout, in one pass.

Each problem has the layout's room SDF, its own local patches (``CompositeSDF``: the grasp target
removed) and, for grasping, its target object's fine SDF at a world pose (``PlacedObjectSDF``). The
expert queries them at every IK and trajectory step for points (P, ..., 3), problem p's points in
row p. Looping over the problems costs some 40 small torch ops per problem and step; here the
patches and the targets of all problems are each stacked (``scene.sdf.SDFStack``) and queried with
one gather, with the same values and gradients as the per-problem queries.
"""

from __future__ import annotations

import torch

from ..scene.sdf import SDFStack
from .grasps import PlacedObjectSDF

FAR = 1e3  # distance of the target of a problem that has none: no cost, finite gradients


class ProblemBatchSDF:
    """``obstacles(base_distance, points)`` and ``targets(points)`` for problems' points (P, ..., 3)."""

    def __init__(self, problems):
        self.problems = list(problems)  # kept: the batch is identified by these objects
        patches = [(p, sdf, lo, hi) for p, prob in enumerate(self.problems) for sdf, lo, hi in prob.obstacles.patches]
        self._patch_rounds = self._rounds(patches)  # a problem's k-th patch overrides its earlier ones, as in CompositeSDF
        targets = [prob.target[0] if prob.target is not None else None for prob in self.problems]
        for prob, t in zip(self.problems, targets):
            if t is not None and not isinstance(t, PlacedObjectSDF):
                raise ValueError(f"problem {prob.layout_seed}:{prob.task_seed}: a target must be a PlacedObjectSDF, "
                                 f"got {type(t).__name__}")
        self.has_targets = any(t is not None for t in targets)
        # below this distance targets(..., near_only=True) is exact: the smallest boundary value of the target
        # grids (about their margin, 6 cm); fixed per batch, so the expert's steps do not recompute it
        self.near_distance = min((t.sdf.boundary_min for t in targets if t is not None), default=0.0)
        if self.has_targets:
            owners = [p for p, t in enumerate(targets) if t is not None]
            self._target_rows = torch.as_tensor(owners)
            self._target_stack = SDFStack([targets[p].sdf.sdf for p in owners])
            self._object_from_world = torch.stack([targets[p].object_from_world for p in owners])  # (T, 4, 4)
            self._boundary_min = torch.tensor([targets[p].sdf.boundary_min for p in owners])  # (T,)

    @staticmethod
    def _rounds(patches):
        """Patches grouped by their rank within their problem: [(rows (R,), stack, lower (R, 3), upper (R, 3))]."""
        by_rank: list[list] = []
        seen: dict[int, int] = {}
        for p, sdf, lo, hi in patches:
            k = seen.get(p, 0)
            seen[p] = k + 1
            while len(by_rank) <= k:
                by_rank.append([])
            by_rank[k].append((p, sdf, lo, hi))
        return [(torch.as_tensor([p for p, *_ in group]), SDFStack([sdf for _, sdf, _, _ in group]),
                 torch.stack([lo for *_, lo, _ in group]), torch.stack([hi for *_, hi in group]))
                for group in by_rank]

    def obstacles(self, base_distance: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """Room distances (P, ...) at points (P, ..., 3) with each problem's patches applied where they hold."""
        distance = base_distance
        for rows, stack, lower, upper in self._patch_rounds:
            sub = points[rows]  # (R, ..., 3)
            shape = (-1,) + (1,) * (sub.ndim - 2) + (3,)
            inside = ((sub >= lower.to(sub).view(shape)) & (sub <= upper.to(sub).view(shape))).all(-1)
            index = inside.nonzero(as_tuple=True)
            if index[0].numel() == 0:
                continue
            values = stack.query(sub[index], index[0])
            distance = distance.index_put((rows[index[0]],) + index[1:], values)
        return distance

    def targets(self, points: torch.Tensor, near_only: bool = False) -> torch.Tensor:
        """Target-object distances (P, ...) at points (P, ..., 3); ``FAR`` for problems without a target.

        near_only: ``FAR`` also beyond each target's grid box instead of the lower bound there (boundary
        value + distance to the box), for callers whose thresholds lie below ``near_distance``: the
        same hinge costs and tests, without the lower bound's work at every point."""
        if not self.has_targets:
            return points.new_full(points.shape[:-1], FAR)
        rows = self._target_rows
        sub = points[rows]  # (T, ..., 3)
        inv = self._object_from_world.to(sub)
        shape = (-1,) + (1,) * (sub.ndim - 2)
        local = torch.einsum("tij,t...j->t...i", inv[:, :3, :3], sub) + inv[:, :3, 3].view(shape + (3,))
        stack = self._target_stack
        lower, upper = stack.lower.to(local).view(shape + (3,)), stack.upper.to(local).view(shape + (3,))
        if near_only:
            distance = local.new_full(local.shape[:-1], FAR)
        else:
            box = torch.maximum(torch.minimum(local, upper), lower)
            distance = torch.linalg.vector_norm(local - box, dim=-1) + self._boundary_min.to(local).view(shape)
        index = ((local >= lower) & (local <= upper)).all(-1).nonzero(as_tuple=True)
        if index[0].numel():
            distance = distance.index_put(index, stack.query(local[index], index[0]))
        out = points.new_full(points.shape[:-1], FAR)
        return out.index_put((rows,), distance) if len(rows) < points.shape[0] else distance
