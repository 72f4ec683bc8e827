"""The training loop (paper Alg. 1): Adam, gradient clipping, EMA, validation, checkpoints, resume, DDP.

Single process: ``train(cfg)``. Several processes: ``torchrun --nproc_per_node N -m
m2diffuser_ros.train.cli --config ...`` (gloo on CPU, NCCL on CUDA); each rank sees its own shard
of every global batch, and rank 0 validates, logs and writes checkpoints.

Outputs under ``train.out_dir``: ``metrics.jsonl`` (one JSON object per log/validation event),
``checkpoints/step_NNNNNNNN/`` (EMA weights + config + metadata, loadable with
``load_checkpoint``, plus ``train_state.pt`` for resuming) and ``final`` -> the last checkpoint.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import platform
import shutil
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import torch
import torch.distributed as dist
from torch.utils.data import DataLoader
from tqdm import tqdm

from m2diffuser_ros.diffusion.checkpoint import save_checkpoint
from m2diffuser_ros.diffusion.model import DiffusionModel

from .config import RunConfig
from .data import GroupedDataset, ShardedBatchSampler, build_datasets, dataset_hash
from .ema import EMA

STATE_FILE = "train_state.pt"


def git_commit() -> dict[str, Any]:
    root = Path(__file__).resolve().parents[2]
    def run(*args):
        try:
            return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, timeout=10).stdout.strip()
        except (OSError, subprocess.SubprocessError):
            return ""
    return {"commit": run("rev-parse", "HEAD") or None, "dirty": bool(run("status", "--porcelain", "--untracked-files=no"))}


def hardware(device: torch.device) -> str:
    if device.type == "cuda":
        return torch.cuda.get_device_name(device)
    try:
        model = next(line.split(":", 1)[1].strip() for line in open("/proc/cpuinfo") if line.startswith("model name"))
    except (OSError, StopIteration):
        model = platform.processor() or "unknown CPU"
    return f"{model}, {os.cpu_count()} CPUs, torch threads {torch.get_num_threads()}"


def latest_checkpoint(out_dir: Path) -> Path | None:
    ckpts = sorted(p for p in (out_dir / "checkpoints").glob("step_*") if (p / STATE_FILE).is_file())
    return ckpts[-1] if ckpts else None


def params_sha256(model: torch.nn.Module) -> str:
    h = hashlib.sha256()
    for k, v in model.state_dict().items():
        h.update(k.encode())
        h.update(v.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()


class _Stop:
    """SIGINT/SIGTERM set a flag; the loop checkpoints and leaves at the next step boundary."""

    def __init__(self):
        self.requested = False
        self._old = {}

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.requested = True

    def __exit__(self, *exc):
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def _to(batch: dict[str, Any], device: torch.device) -> dict[str, Any]:
    return {k: v.to(device, non_blocking=True) if isinstance(v, torch.Tensor) else v for k, v in batch.items()}


@torch.no_grad()
def evaluate(model: DiffusionModel, loader: DataLoader, batches: int, seed: int, device: torch.device,
             tasks: tuple[str, ...]) -> dict[str, float]:
    """Mean ε-loss on the first ``batches`` validation batches with a fixed seed (comparable across calls)."""
    model.eval()
    gen = torch.Generator(device=device).manual_seed(seed)
    losses, task_ids = [], []
    for i, batch in enumerate(loader):
        if i >= batches:
            break
        batch = _to(batch, device)
        losses.append(model.loss(batch, gen, reduction="none").cpu())
        task_ids.append(batch["task"].cpu())
    loss, task = torch.cat(losses), torch.cat(task_ids)
    out = {"val_loss": loss.mean().item(), "val_samples": len(loss)}
    for i, name in enumerate(tasks):
        if (task == i).any():
            out[f"val_loss_{name}"] = loss[task == i].mean().item()
    return out


def train(cfg: RunConfig, resume: bool = True) -> dict[str, Any]:
    """Run (or resume) training; returns the final metadata dict (rank 0; other ranks get theirs too)."""
    tc = cfg.train
    world = int(os.environ.get("WORLD_SIZE", "1"))
    rank = int(os.environ.get("RANK", "0"))
    local_rank = int(os.environ.get("LOCAL_RANK", "0"))
    use_cuda = tc.device == "cuda" or (tc.device == "auto" and torch.cuda.is_available())
    if tc.device == "cuda" and not torch.cuda.is_available():
        raise RuntimeError("train.device is 'cuda' but CUDA is not available")
    device = torch.device(f"cuda:{local_rank}" if use_cuda else "cpu")
    if use_cuda:
        torch.cuda.set_device(device)
    if tc.torch_threads:
        torch.set_num_threads(tc.torch_threads)
    distributed = world > 1
    if distributed and not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo")
    out_dir = Path(tc.out_dir)
    is_main = rank == 0
    if is_main:
        out_dir.mkdir(parents=True, exist_ok=True)

    torch.manual_seed(tc.seed)
    model = DiffusionModel(cfg.model_config).to(device)
    train_ds, val_ds = build_datasets(cfg.data, tc.seed)
    train_ds = GroupedDataset(train_ds, cfg.model, cfg.data.cache_grouping, cfg.data.grouping_cache_dir)
    val_ds = GroupedDataset(val_ds, cfg.model, cfg.data.cache_grouping, cfg.data.grouping_cache_dir)
    optimizer = torch.optim.Adam(model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
    ema = EMA(model, tc.ema_decay)
    gen = torch.Generator(device=device).manual_seed(tc.seed * 7919 + rank)
    step, wall_before, samples_seen = 0, 0.0, 0

    ckpt = latest_checkpoint(out_dir) if resume else None
    if ckpt is not None:
        state = torch.load(ckpt / STATE_FILE, map_location="cpu", weights_only=False)
        saved = state["model_config"]
        if saved != cfg.model_config.to_dict():
            from m2diffuser_ros.diffusion.checkpoint import CheckpointMismatchError, config_diff

            raise CheckpointMismatchError(ckpt, "cannot resume: the run config's model differs from the checkpoint's "
                                          "(checkpoint vs config)", config_diff(saved, cfg.model_config.to_dict()))
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        ema.load_state_dict(state["ema"])
        gens = state["generators"]
        if len(gens) == world:
            gen.set_state(gens[rank])
        else:
            gen.manual_seed(tc.seed * 7919 + rank + 104729 * state["step"])
        step, wall_before, samples_seen = state["step"], state["wall_time_s"], state["samples_seen"]
        if is_main:
            print(f"resuming from {ckpt} at step {step}", flush=True)

    net = model
    if distributed:
        net = torch.nn.parallel.DistributedDataParallel(model, device_ids=[local_rank] if use_cuda else None)
    sampler = ShardedBatchSampler(len(train_ds), tc.batch_size, rank, world, tc.seed, start_step=step)
    workers = cfg.data.num_workers
    loader = DataLoader(train_ds, batch_sampler=sampler, num_workers=workers, pin_memory=use_cuda,
                        persistent_workers=workers > 0)
    val_loader = DataLoader(val_ds, batch_size=tc.batch_size, shuffle=False, num_workers=0)
    eval_model = DiffusionModel(cfg.model_config).to(device) if is_main else None

    data_hash = dataset_hash(train_ds.base, cfg.data) if is_main else None
    base_meta = {
        "dataset_hash": data_hash, "dataset_size": {"train": len(train_ds), "val": len(val_ds)},
        "data": dataclasses.asdict(cfg.data), "train": dataclasses.asdict(tc), "git": git_commit(),
        "torch": torch.__version__, "device": str(device), "hardware": hardware(device), "world_size": world,
    }
    metrics_file = out_dir / "metrics.jsonl"
    last: dict[str, Any] = {}

    def log(record: dict[str, Any]) -> None:
        if is_main:
            with metrics_file.open("a") as f:
                f.write(json.dumps(record) + "\n")

    def save(val: dict[str, Any]) -> Path:
        path = out_dir / "checkpoints" / f"step_{step:08d}"
        gens = [gen.get_state()]
        if distributed:
            gathered: list[Any] = [None] * world
            dist.all_gather_object(gathered, gen.get_state().cpu())
            gens = gathered
        if is_main:
            tmp = path.with_name(path.name + ".tmp")
            shutil.rmtree(tmp, ignore_errors=True)
            ema.copy_to(eval_model)  # every key of the state dict: the EMA holds buffers too
            meta = {**base_meta, "steps": step, "samples_seen": samples_seen, "epochs": samples_seen / len(train_ds),
                    "wall_time_s": round(wall_before + time.perf_counter() - t_start, 1),
                    "final_losses": {"train": last.get("loss"), **val}, "created_unix": int(time.time())}
            save_checkpoint(tmp, eval_model, meta)
            torch.save({"model": model.state_dict(), "optimizer": optimizer.state_dict(), "ema": ema.state_dict(),
                        "generators": gens, "step": step, "samples_seen": samples_seen,
                        "wall_time_s": meta["wall_time_s"], "model_config": cfg.model_config.to_dict()}, tmp / STATE_FILE)
            shutil.rmtree(path, ignore_errors=True)
            tmp.rename(path)
            final = out_dir / "final"
            if final.is_symlink() or final.exists():
                final.unlink()
            final.symlink_to(Path("checkpoints") / path.name)
            old = sorted((out_dir / "checkpoints").glob("step_*"))[:-tc.keep_checkpoints]
            for p in old:
                shutil.rmtree(p, ignore_errors=True)
        if distributed:
            dist.barrier()
        return path

    t_start = time.perf_counter()
    pbar = tqdm(total=tc.max_steps, initial=step, disable=not (is_main and tc.progress), dynamic_ncols=True,
                mininterval=1.0 if os.isatty(2) else 30.0, desc="train")
    window_loss, window_n, window_t = 0.0, 0, time.perf_counter()
    val: dict[str, Any] = {}
    stopped = False
    with _Stop() as stop:
        batches = iter(loader)
        while step < tc.max_steps:
            batch = _to(next(batches), device)
            net.train()
            loss = net(batch, gen)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            optimizer.step()
            step += 1
            ema.update(model, step)
            samples_seen += tc.batch_size * world
            window_loss += loss.item()
            window_n += 1
            pbar.update(1)
            if step % tc.log_every == 0 or step == tc.max_steps:
                mean = torch.tensor([window_loss / window_n], device=device)
                if distributed:
                    dist.all_reduce(mean)
                    mean /= world
                now = time.perf_counter()
                rate = window_n * tc.batch_size * world / (now - window_t)
                last = {"step": step, "loss": mean.item(), "grad_norm": float(grad_norm), "samples_per_s": round(rate, 2),
                        "wall_s": round(wall_before + now - t_start, 1)}
                log(last)
                pbar.set_postfix(loss=f"{last['loss']:.4f}", samples_s=f"{rate:.1f}")
                if is_main and not os.isatty(2):
                    print(f"step {step} loss {last['loss']:.4f} grad {last['grad_norm']:.3f} samples/s {rate:.1f}", flush=True)
                window_loss, window_n, window_t = 0.0, 0, time.perf_counter()
            if step % tc.val_every == 0 or step == tc.max_steps:
                if is_main:
                    ema.copy_to(eval_model)
                    val = evaluate(eval_model, val_loader, tc.val_batches, tc.seed + 12345, device, cfg.tasks)
                    log({"step": step, **val})
                    print(f"step {step} " + " ".join(f"{k} {v:.4f}" for k, v in val.items() if k != "val_samples"), flush=True)
                if distributed:
                    dist.barrier()
            flag = torch.tensor([1.0 if stop.requested else 0.0])
            if distributed:
                dist.all_reduce(flag)
            if step % tc.ckpt_every == 0 or step == tc.max_steps or flag.item() > 0:
                save(val)
            if flag.item() > 0:
                stopped = True
                if is_main:
                    print(f"interrupted: checkpoint at step {step}; run again with the same config to resume", flush=True)
                break
    pbar.close()
    result = {**base_meta, "steps": step, "stopped_early": stopped, "final_losses": {"train": last.get("loss"), **val},
              "wall_time_s": round(wall_before + time.perf_counter() - t_start, 1)}
    if distributed:
        hashes: list[Any] = [None] * world
        dist.all_gather_object(hashes, params_sha256(model))
        result["ddp"] = {"param_sha256_per_rank": hashes, "ranks_agree": len(set(hashes)) == 1}
        if is_main:
            (out_dir / "ddp_check.json").write_text(json.dumps(result["ddp"], indent=2) + "\n")
        dist.barrier()
        dist.destroy_process_group()
    return result
