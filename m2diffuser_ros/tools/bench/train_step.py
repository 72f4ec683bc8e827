"""Training-step benchmark: where one optimisation step of a run config's recipe spends its time.

    m2diffuser-bench train_step [--config config/train_cpu.yaml] [--threads 1] [--repeats 20]

The step is the trainer's own (``Trainer.step``: data from its loader, ``DiffusionModel.loss`` with the
config's noise draws, Adam, clipping, EMA), timed whole and split into phases on the same batches:

- ``data``: the next batch from the trainer's loader (dataset read + cached FPS/kNN grouping, collation);
- ``encoder_fwd`` / ``encoder_bwd``: the PointNet++ scene encoder (B scenes) forward, and its backward from
  the gradient of its tokens;
- ``denoiser_fwd`` / ``denoiser_bwd``: noising, the blocks' scene key/value projections and the transformer
  on B × noise_draws trajectories, the loss, and its backward down to the scene tokens;
- ``optimiser``: gradient-norm clipping, the Adam step and the EMA update.

The phased step computes the same loss as ``DiffusionModel.loss`` (checked: ``max_loss_diff``). Each
phase is reported as median and minimum ms over ``--repeats`` steps after two warm-up steps; other
processes on the machine move the median, the minimum less. ``samples_per_s`` counts scenes (the batch
size), as the trainer's log does; ``epoch_h`` is one pass over the training split at that rate. The token
cache's costs (``train.token_cache_steps``, ``train/token_cache.py``) come with it: a cached step, the cache's
refresh per sample, and the samples/s of the config's cycle when it has one. The run's
out_dir and state_dir are replaced by a temporary folder: nothing is resumed or written.
"""

from __future__ import annotations

import os
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import torch

from m2diffuser_ros.diffusion.network import SceneEncoding, count_parameters
from m2diffuser_ros.resources import REPO_ROOT

DEFAULT_CONFIG = REPO_ROOT / "config" / "train_cpu.yaml"
PHASES = ("data", "encoder_fwd", "denoiser_fwd", "denoiser_bwd", "encoder_bwd", "optimiser")


def _now() -> tuple[float, float]:
    return time.perf_counter(), time.process_time()


def phased_step(trainer, batch: dict) -> tuple[dict[str, tuple[float, float]], float]:
    """One optimisation step of ``trainer`` on ``batch`` with the phases timed: ({phase: (wall s, CPU s)}, loss)."""
    from m2diffuser_ros.train.trainer import _to

    tc, model = trainer.tc, trainer.model
    net, k = model.net, tc.noise_draws
    times = {}
    t0 = _now()
    batch = _to(batch, trainer.device)
    model.train()
    grouping = {key: v for key, v in batch.items() if key.startswith(("center", "neighbours"))} or None
    tokens, centres = net.scene_encoder(batch["points"], batch["segments"], grouping)
    t1 = _now()
    leaf = tokens.detach().requires_grad_()
    traj = batch["trajectory"]
    x0 = model.normalizer.normalize(traj).repeat_interleave(k, 0)
    t = torch.randint(0, model.schedule.num_steps, (x0.shape[0],), generator=trainer.gen, device=traj.device)
    noise = torch.randn(x0.shape, generator=trainer.gen, device=traj.device, dtype=x0.dtype)
    x_t = model.schedule.q_sample(x0, t, noise)
    scene = SceneEncoding(leaf, centres, [blk.scene_kv(leaf) for blk in net.blocks])
    first = 0
    if model.config.diffusion.inpaint_q0_in_training:
        x_t, first = torch.cat([x0[:, :1], x_t[:, 1:]], 1), 1
    loss = (net(x_t, t, scene)[:, first:] - noise[:, first:]).square().mean()
    t2 = _now()
    trainer.optimizer.zero_grad(set_to_none=True)
    loss.backward()
    t3 = _now()
    tokens.backward(leaf.grad)
    t4 = _now()
    torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
    for group in trainer.optimizer.param_groups:
        group["lr"] = trainer.learning_rate(trainer.step_count + 1)
    trainer.optimizer.step()
    trainer.step_count += 1
    trainer.ema.update(model, trainer.step_count)
    t5 = _now()
    marks = (t0, t1, t2, t3, t4, t5)
    for name, a, b in zip(PHASES[1:], marks, marks[1:]):
        times[name] = (b[0] - a[0], b[1] - a[1])
    return times, loss.item()


def _stats(values: list[tuple[float, float]]) -> dict[str, float]:
    wall, cpu = [w for w, _ in values], [c for _, c in values]
    return {"median_ms": round(1e3 * statistics.median(wall), 2), "min_ms": round(1e3 * min(wall), 2),
            "cpu_median_ms": round(1e3 * statistics.median(cpu), 2)}


def cached_steps(trainer, repeats: int, samples: int = 128) -> dict[str, float]:
    """The token cache's costs (``train.token_cache_steps``): its refresh per sample (on the first ``samples``
    training samples: data + encoder forward without gradients) and a cached step (gather, denoiser, Adam)."""
    from torch.utils.data import Subset

    from m2diffuser_ros.train.token_cache import TokenCache

    n = min(samples, len(trainer.train_ds))
    cache = TokenCache(Subset(trainer.train_ds, range(n)), 2 * trainer.tc.batch_size, trainer.device)
    w0, c0 = _now()
    cache.refresh(trainer.model)
    refresh, refresh_cpu = (time.perf_counter() - w0) / n, (time.process_time() - c0) / n
    own, trainer.token_cache = trainer.token_cache, cache
    gen = torch.Generator().manual_seed(0)
    times, cpu = [], []
    try:
        for i in range(2 + max(1, repeats)):
            indices = torch.randint(0, n, (trainer.tc.batch_size,), generator=gen).tolist()
            w0, c0 = _now()
            trainer.cached_step(indices)
            if i >= 2:
                times.append(time.perf_counter() - w0)
                cpu.append(time.process_time() - c0)
    finally:
        trainer.token_cache = own
    return {"cached_step_median_ms": round(1e3 * statistics.median(times), 2), "cached_step_min_ms": round(1e3 * min(times), 2),
            "cached_step_cpu_median_ms": round(1e3 * statistics.median(cpu), 2), "refresh_ms_per_sample": round(1e3 * refresh, 2),
            "refresh_cpu_ms_per_sample": round(1e3 * refresh_cpu, 2)}


def cycle_rate(tc, step_s: float, step_cpu_s: float, cached: dict[str, float], n_train: int) -> dict[str, float]:
    """samples/s (wall, and per CPU second) of the config's token-cache cycle: ordinary steps, one refresh of the
    whole split, cached steps; and of a run that never unfreezes the encoder (its one refresh left out)."""
    out = {"frozen_encoder_samples_per_s": round(tc.batch_size / cached["cached_step_median_ms"] * 1e3, 2),
           "frozen_encoder_samples_per_cpu_s": round(tc.batch_size / cached["cached_step_cpu_median_ms"] * 1e3, 2)}
    if tc.token_cache_steps:
        u, f = tc.encoder_train_steps, tc.token_cache_steps
        for suffix, step, key in (("", step_s, ""), ("_cpu", step_cpu_s, "_cpu")):
            refresh = n_train * cached[f"refresh{key}_ms_per_sample"] / 1e3 if u else 0.0
            cycle = u * step + f * cached[f"cached_step{key}_median_ms"] / 1e3 + refresh
            out[f"cycle_samples_per{suffix}_s"] = round((u + f) * tc.batch_size / cycle, 2)
    return out


def make_trainer(config: Path, threads: int):
    """A Trainer of the run config at ``config`` that resumes nothing and writes only to a temporary folder."""
    from m2diffuser_ros.train.config import load_run_config
    from m2diffuser_ros.train.trainer import Trainer

    cfg = load_run_config(config)
    tmp = tempfile.mkdtemp(prefix="m2d-bench-train-")
    cfg = cfg.replace_train(out_dir=tmp, state_dir="", torch_threads=threads or cfg.train.torch_threads, progress=False)
    return Trainer(cfg, resume=False)


def run(args) -> dict:
    from m2diffuser_ros.train.trainer import _to

    config = Path(getattr(args, "config", None) or DEFAULT_CONFIG)
    trainer = make_trainer(config, args.threads)
    tc = trainer.tc
    batches = iter(trainer.loader)
    # the same loss as the trainer's: the phased split must not change the computation
    probe = next(batches)
    state = trainer.gen.get_state()
    with torch.no_grad():
        reference = trainer.model.loss(_to(probe, trainer.device), trainer.gen, noise_draws=tc.noise_draws).item()
    trainer.gen.set_state(state)
    _, phased = phased_step(trainer, probe)
    parts: dict[str, list[tuple[float, float]]] = {p: [] for p in PHASES}
    whole, cpu = [], []
    for i in range(2 + max(1, args.repeats)):
        w0, c0 = _now()
        batch = next(batches)
        data = (time.perf_counter() - w0, time.process_time() - c0)
        times, _ = phased_step(trainer, batch)
        check = next(batches)
        c0, w0 = time.process_time(), time.perf_counter()
        trainer.step(check)  # the trainer's own step (data excluded), as a check on the phases' sum
        step_s, cpu_s = time.perf_counter() - w0, time.process_time() - c0
        if i < 2:
            continue
        parts["data"].append(data)
        for p, v in times.items():
            parts[p].append(v)
        whole.append(step_s)
        cpu.append(cpu_s)
    cached = cached_steps(trainer, args.repeats)
    shutil.rmtree(trainer.out_dir, ignore_errors=True)
    data_ms = statistics.median(w for w, _ in parts["data"])
    step_ms = statistics.median(whole)
    per_step = data_ms + step_ms
    per_step_cpu = statistics.median(c for _, c in parts["data"]) + statistics.median(cpu)
    n_train = len(trainer.train_ds)
    rate = tc.batch_size / per_step
    return {
        "benchmark": "train_step",
        "config": str(config),
        "parameters": count_parameters(trainer.model),
        "encoder_parameters": count_parameters(trainer.model.net.scene_encoder),
        "batch_size": tc.batch_size,
        "noise_draws": tc.noise_draws,
        "num_workers": trainer.cfg.data.num_workers,
        "threads": torch.get_num_threads(),
        "repeats": args.repeats,
        "phases": {p: _stats(v) for p, v in parts.items()},
        "phases_sum_median_ms": round(1e3 * sum(statistics.median(w for w, _ in v) for v in parts.values()), 2),
        "phases_sum_cpu_median_ms": round(1e3 * sum(statistics.median(c for _, c in v) for v in parts.values()), 2),
        "step_median_ms": round(1e3 * step_ms, 2),
        "step_min_ms": round(1e3 * min(whole), 2),
        "step_process_cpu_median_ms": round(1e3 * statistics.median(cpu), 2),
        "samples_per_s": round(rate, 2),
        "samples_per_s_at_min": round(tc.batch_size / (min(w for w, _ in parts["data"]) + min(whole)), 2),
        # per CPU second of this process (1 thread: the rate of an unshared core; more threads: per core-second)
        "samples_per_cpu_s": round(tc.batch_size / per_step_cpu, 2),
        "train_samples": n_train,
        "epoch_h": round(n_train / rate / 3600.0, 3),
        "max_loss_diff": abs(phased - reference),
        **cached,
        **cycle_rate(tc, per_step, per_step_cpu, cached, n_train),
        "load_average_1min": round(os.getloadavg()[0], 2),
    }
