"""Denoising score matching on SE(3) for the grasp energy (Urain et al. 2023), one network for all σ.

Per good grasp H: σ = σ_min·(σ_max/σ_min)^u, u ~ U(0, 1); ε = σ·z, z ~ N(0, I₆) in body-frame
tangent units (translation in units of translation_scale); H' = H·Exp(ε). The tangent δ* that
returns H' to H is (−Exp(ω)ᵀv, −ω); the perturbation's score at H' is δ*/σ², so the σ-normalised
energy Ê = σ·E must have ∇_δ Ê(H'·Exp(δ))|₀ = −δ*/σ:  L_DSM = E‖∇_δ Ê + δ*/σ‖².
Optional ranking term (rank_weight): softplus(Ê(good, σ) − Ê(bad, σ)) against verified bad poses at
the same σ, so energies also order grasps far from the good set; rank_pairs "object" compares
grasps of the same object, "batch" every good with every bad grasp of the batch (DSM leaves each
object's energy offset free; this fixes it, so energies compare across objects too).
"""

from __future__ import annotations

import json
import math
import subprocess
import time
from pathlib import Path

import torch

from ..robot import RobotModel
from .checkpoint import save_grasp_energy
from .config import GraspEnergyRecipe
from .dataset import GraspBatches, data_hash, load_split
from .model import GraspEnergyNetwork, count_parameters, gripper_query_points
from .se3 import so3_exp


def tangent_poses(poses: torch.Tensor, delta: torch.Tensor, translation_scale: float) -> torch.Tensor:
    """First-order H·Exp(δ) (exact value and gradient at δ = 0, twice differentiable)."""
    from ..robot.geometry import skew

    out = torch.zeros_like(poses)
    R = poses[..., :3, :3]
    out[..., :3, :3] = R + R @ skew(delta[..., 3:])
    out[..., :3, 3] = poses[..., :3, 3] + (R @ (translation_scale * delta[..., :3, None]))[..., 0]
    out[..., 3, 3] = 1.0
    return out


def dsm_loss(net: GraspEnergyNetwork, batch: dict[str, torch.Tensor], rank_weight: float,
             generator: torch.Generator, rank_pairs: str = "batch") -> tuple[torch.Tensor, dict[str, float]]:
    cfg = net.config
    enc = net.encode(batch["points"])
    good = batch["good"]
    S, G = good.shape[:2]
    u = torch.rand((S, G), generator=generator)
    sigma = cfg.sigma_min * (cfg.sigma_max / cfg.sigma_min) ** u
    z = torch.randn((S, G, 6), generator=generator)
    v, w = sigma[..., None] * z[..., :3], sigma[..., None] * z[..., 3:]
    Rw = so3_exp(w)
    noisy = good.clone()
    noisy[..., :3, :3] = good[..., :3, :3] @ Rw
    noisy[..., :3, 3] = good[..., :3, 3] + (good[..., :3, :3] @ (cfg.translation_scale * v[..., None]))[..., 0]
    target = torch.cat([-(Rw.transpose(-1, -2) @ v[..., None])[..., 0], -w], -1) / sigma[..., None]  # δ*/σ
    delta = torch.zeros((S, G, 6), requires_grad=True)
    e = net.energy(enc, tangent_poses(noisy, delta, cfg.translation_scale), sigma)
    (grad,) = torch.autograd.grad(e.sum(), delta, create_graph=True)
    dsm = (grad + target).square().sum(-1).mean()
    loss, stats = dsm, {"dsm": float(dsm.detach())}
    if rank_weight > 0:
        half = max(1, G // 2)  # half the grasps suffice for the ranking term (it is cheap next to DSM's double backward)
        if rank_pairs == "object":  # good vs bad of the same object, each pair at its own σ
            sigma_r = cfg.sigma_min * (cfg.sigma_max / cfg.sigma_min) ** torch.rand((S, half), generator=generator)
            margin = torch.nn.functional.softplus(net.energy(enc, good[:, :half], sigma_r)
                                                  - net.energy(enc, batch["bad"][:, :half], sigma_r)).mean()
        else:  # every good vs every bad grasp of the batch at one σ: energies comparable across objects
            sigma_r = float(cfg.sigma_min * (cfg.sigma_max / cfg.sigma_min) ** torch.rand((), generator=generator))
            eg = net.energy(enc, good[:, :half], sigma_r).reshape(-1)
            eb = net.energy(enc, batch["bad"][:, :half], sigma_r).reshape(-1)
            margin = torch.nn.functional.softplus(eg[:, None] - eb[None, :]).mean()
        loss = loss + rank_weight * margin
        stats["rank"] = float(margin.detach())
    stats["loss"] = float(loss.detach())
    return loss, stats


def learning_rate(base: float, step: int, steps: int, elapsed_s: float, budget_s: float) -> float:
    """Linear warm-up over 2 % of the steps, then cosine to 5 % of ``base`` over the progress
    (steps done or wall time used, whichever is further), so a run cut by its time budget still anneals."""
    warm = max(1, steps // 50)
    if step < warm:
        return base * (step + 1) / warm
    progress = min(1.0, max(step / steps, elapsed_s / budget_s))
    return base * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * progress)))


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                              cwd=Path(__file__).resolve().parents[2]).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""


def train(recipe: GraspEnergyRecipe, max_steps: int | None = None, max_minutes: float | None = None,
          log=print) -> dict:
    """Train from ``recipe`` (data generated beforehand); writes <out_dir>/final and metrics.jsonl."""
    from .evaluate import EvalSettings, evaluate

    tc, mc = recipe.train, recipe.model
    torch.set_num_threads(tc.threads)
    torch.manual_seed(tc.seed)
    data_dir = Path(tc.data_dir)
    train_set, heldout = load_split(data_dir / "train.npz"), load_split(data_dir / "heldout.npz")
    robot = RobotModel()
    net = GraspEnergyNetwork(mc, gripper_query_points(robot, mc))
    opt = torch.optim.Adam(net.parameters(), lr=tc.lr)
    steps = max_steps or tc.steps
    budget = 60.0 * (max_minutes or tc.max_minutes)
    batches = GraspBatches(train_set, mc.points, tc.seed)
    gen = torch.Generator().manual_seed(tc.seed)
    out = Path(tc.out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = (out / "metrics.jsonl").open("w")
    start, step, stats = time.perf_counter(), 0, {}
    quick = EvalSettings(max_grasps=64)
    while step < steps and time.perf_counter() - start < budget:
        batch = batches.sample(tc.objects_per_batch, tc.grasps_per_object)
        loss, stats = dsm_loss(net, batch, tc.rank_weight, gen, tc.rank_pairs)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(net.parameters(), tc.grad_clip)
        for group in opt.param_groups:  # warm-up, then cosine over the progress in steps or wall time
            group["lr"] = learning_rate(tc.lr, step, steps, time.perf_counter() - start, budget)
        opt.step()
        step += 1
        row = {"step": step, "wall_s": round(time.perf_counter() - start, 1), **{k: round(v, 5) for k, v in stats.items()}}
        if step % tc.eval_every == 0:
            net.eval()
            row["heldout"] = evaluate(net, heldout, quick, robot, descent=False)
            net.train()
        if step % tc.log_every == 0 or "heldout" in row:
            log(json.dumps(row))
            metrics.write(json.dumps(row) + "\n")
            metrics.flush()
    wall = time.perf_counter() - start
    net.eval()
    meta = {"steps": step, "planned_steps": steps, "wall_s": round(wall, 1), "final": stats,
            "parameters": count_parameters(net), "threads": tc.threads, "torch": torch.__version__,
            "train_instances": len(train_set), "heldout_instances": len(heldout),
            "train_good_grasps": int(sum(len(i.good) for i in train_set)),
            "data_hash": {s: data_hash(data_dir / f"{s}.npz") for s in ("train", "heldout")},
            "recipe": {"train": recipe.train.__dict__, "data": {k: (list(v) if isinstance(v, tuple) else v)
                                                                   for k, v in recipe.data.__dict__.items()}},
            "git_commit": _git_commit(), "stopped_by": "steps" if step >= steps else "max_minutes"}
    save_grasp_energy(out / "final", net, meta)
    metrics.close()
    log(f"trained {step} steps in {wall / 60:.1f} min -> {out / 'final'}")
    return meta
