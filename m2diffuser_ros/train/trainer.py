"""The training loop (paper Alg. 1): Adam, gradient clipping, EMA, validation, checkpoints, resume, DDP.

Single process: ``train(cfg)`` (``Trainer(cfg).run()``). Several processes: ``torchrun --nproc_per_node N
-m m2diffuser_ros.train.cli --config ...`` (gloo on CPU, NCCL on CUDA); each rank sees its own shard
of every global batch, and rank 0 validates, logs and writes checkpoints.

Outputs under ``train.out_dir``: ``metrics.jsonl`` (one JSON object per log/validation event),
``checkpoints/step_NNNNNNNN/`` (EMA weights + config + metadata, loadable with ``load_checkpoint``,
plus the resumable state of ``state.py``) and ``final`` -> the last checkpoint. With ``train.state_dir``
the state is also written there every ``state_every_min`` minutes (a folder meant to be committed, so
that the same command resumes on a new machine); a run resumes from whichever of the two is newer.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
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
from torch.utils.data import DataLoader, Subset
from tqdm import tqdm

from ..diffusion.checkpoint import CheckpointMismatchError, config_diff, save_checkpoint
from ..diffusion.model import DiffusionModel
from .config import RunConfig
from .data import GroupedDataset, ShardedBatchSampler, build_datasets, dataset_hash
from .ema import EMA
from .state import TrainState, has_state, load_state, read_step, save_state, tensor_bytes
from .token_cache import TokenCache, cached_loss


class DataChangedError(ValueError):
    """The training data differs from the data the state to resume from was trained on."""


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
    ckpts = sorted(p for p in (out_dir / "checkpoints").glob("step_*") if has_state(p))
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


class Trainer:
    """One training run: ``__init__`` sets up (device, model, data, optimiser) and resumes; ``run`` loops.

    ``step`` is one optimisation step, ``validate`` the fixed-seed validation loss, ``save`` a checkpoint
    (and the committed state when due). ``allow_new_data`` resumes even if the data's hash changed.
    """

    def __init__(self, cfg: RunConfig, resume: bool = True, allow_new_data: bool = False):
        self.cfg = cfg
        tc = self.tc = cfg.train
        self.world = int(os.environ.get("WORLD_SIZE", "1"))
        self.rank = int(os.environ.get("RANK", "0"))
        local_rank = int(os.environ.get("LOCAL_RANK", "0"))
        use_cuda = tc.device == "cuda" or (tc.device == "auto" and torch.cuda.is_available())
        if tc.device == "cuda" and not torch.cuda.is_available():
            raise RuntimeError("train.device is 'cuda' but CUDA is not available")
        self.device = torch.device(f"cuda:{local_rank}" if use_cuda else "cpu")
        if use_cuda:
            torch.cuda.set_device(self.device)
        if tc.torch_threads:
            torch.set_num_threads(tc.torch_threads)
        self.distributed = self.world > 1
        if self.distributed and tc.token_cache_steps:
            raise ValueError("train.token_cache_steps is for one process: set it to 0 for a DDP run")
        if self.distributed and not dist.is_initialized():
            dist.init_process_group("nccl" if use_cuda else "gloo")
        self.out_dir = Path(tc.out_dir)
        self.is_main = self.rank == 0
        if self.is_main:
            self.out_dir.mkdir(parents=True, exist_ok=True)

        torch.manual_seed(tc.seed)
        self.model = DiffusionModel(cfg.model_config).to(self.device)
        train_ds, val_ds = build_datasets(cfg.data, tc.seed)
        self.train_ds = GroupedDataset(train_ds, cfg.model, cfg.data.cache_grouping, cfg.data.grouping_cache_dir)
        self.val_ds = GroupedDataset(val_ds, cfg.model, cfg.data.cache_grouping, cfg.data.grouping_cache_dir)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=tc.lr, weight_decay=tc.weight_decay)
        self.ema = EMA(self.model, tc.ema_decay)
        self.gen = torch.Generator(device=self.device).manual_seed(tc.seed * 7919 + self.rank)
        self.step_count, self.wall_before, self.samples_seen, self.warmup_from = 0, 0.0, 0, 0
        self.cpu_before = 0.0  # process CPU seconds of earlier runs (a budget that other jobs on the machine do not move)
        self.data_hash = dataset_hash(self.train_ds.base, cfg.data)
        if resume:
            self.resume(allow_new_data)

        self.net = self.model
        if self.distributed:
            self.net = torch.nn.parallel.DistributedDataParallel(self.model, device_ids=[local_rank] if use_cuda else None)
        self.loader = self.make_loader(self.step_count)
        self.token_cache = TokenCache(self.train_ds, 2 * tc.batch_size, self.device) if tc.token_cache_steps else None
        self._batches: Any = None  # the cycle's current source: loader batches (ordinary steps) ...
        self._indices: Any = None  # ... or index batches (cached steps)
        # a fixed random order, so that the first val_batches batches mix every task (the dataset lists them in blocks)
        order = torch.randperm(len(self.val_ds), generator=torch.Generator().manual_seed(tc.seed + 1)).tolist()
        self.val_loader = DataLoader(Subset(self.val_ds, order), batch_size=tc.batch_size, shuffle=False, num_workers=0)
        self.eval_model = DiffusionModel(cfg.model_config).to(self.device) if self.is_main else None
        self.base_meta = {
            "dataset_hash": self.data_hash, "dataset_size": {"train": len(self.train_ds), "val": len(self.val_ds)},
            "data": dataclasses.asdict(cfg.data), "train": dataclasses.asdict(tc), "git": git_commit(),
            "torch": torch.__version__, "device": str(self.device), "hardware": hardware(self.device),
            "world_size": self.world,
        }
        self.last: dict[str, Any] = {}
        self.val: dict[str, Any] = {}
        self.t_start = time.perf_counter()
        self.cpu_start = time.process_time()
        self.last_state_write = self.t_start

    def make_loader(self, start_step: int) -> DataLoader:
        """The training batches from optimisation step ``start_step`` on (the order is a function of the step)."""
        workers = self.cfg.data.num_workers
        return DataLoader(self.train_ds, batch_sampler=self.make_sampler(start_step), num_workers=workers,
                          pin_memory=self.device.type == "cuda", persistent_workers=workers > 0)

    def make_sampler(self, start_step: int) -> ShardedBatchSampler:
        tc = self.tc
        return ShardedBatchSampler(len(self.train_ds), tc.batch_size, self.rank, self.world, tc.seed, start_step=start_step)

    # ------------------------------------------------------------------ resume
    def resume_source(self) -> Path | None:
        """The newest state: the latest local checkpoint or ``train.state_dir``, whichever has the higher step."""
        found = [p for p in (latest_checkpoint(self.out_dir),
                             Path(self.tc.state_dir) if self.tc.state_dir else None) if p is not None and has_state(p)]
        return max(found, key=read_step) if found else None

    def resume(self, allow_new_data: bool = False) -> None:
        source = self.resume_source()
        if source is None:
            return
        state = load_state(source)
        if state.model_config != self.cfg.model_config.to_dict():
            raise CheckpointMismatchError(source, "cannot resume: the run config's model differs from the checkpoint's "
                                          "(checkpoint vs config)", config_diff(state.model_config,
                                                                                self.cfg.model_config.to_dict()))
        if state.dataset_hash and state.dataset_hash != self.data_hash:
            message = (f"{source}: the training data changed since this state was written (dataset hash "
                       f"{state.dataset_hash} vs {self.data_hash}); restore the same split, or resume with --allow-new-data")
            if not allow_new_data:
                raise DataChangedError(message)
            print(f"warning: {message}", flush=True)
        self.model.load_state_dict(state.model)
        self.ema.load_state_dict(state.ema)
        if state.has_moments:
            self.optimizer.load_state_dict(state.optimizer)
            self.warmup_from = state.warmup_from
        else:
            self.warmup_from = state.step  # a fresh Adam: warm the learning rate up again from here
        if len(state.generators) == self.world:
            self.gen.set_state(state.generators[self.rank])
        else:
            self.gen.manual_seed(self.tc.seed * 7919 + self.rank + 104729 * state.step)
        self.step_count, self.wall_before, self.samples_seen = state.step, state.wall_time_s, state.samples_seen
        self.cpu_before = float(state.extra.get("cpu_time_s", 0.0))
        if self.is_main:
            moments = "" if state.has_moments else " (no optimiser moments: fresh Adam, learning-rate warm-up)"
            print(f"resuming from {source} at step {state.step}{moments}", flush=True)

    # ------------------------------------------------------------------ one step, validation, saving
    def learning_rate(self, step: int) -> float:
        """The learning rate of optimisation step ``step`` (1-based): a linear warm-up from ``warmup_from``, then
        ``lr``, then from ``lr_decay_start`` a cosine down to ``lr_final`` at ``max_steps``."""
        tc = self.tc
        lr = tc.lr
        if tc.lr_decay_start and step > tc.lr_decay_start:
            frac = min(1.0, (step - tc.lr_decay_start) / (tc.max_steps - tc.lr_decay_start))
            lr = tc.lr_final + 0.5 * (tc.lr - tc.lr_final) * (1.0 + math.cos(math.pi * frac))
        if tc.lr_warmup_steps > 0:
            lr *= min(1.0, (step - self.warmup_from) / tc.lr_warmup_steps)
        return lr

    def step(self, batch: dict[str, Any]) -> dict[str, float]:
        """One optimisation step on ``batch``; returns its loss and gradient norm."""
        batch = _to(batch, self.device)
        self.net.train()
        return self.apply(self.net(batch, self.gen, self.tc.noise_draws))

    def cached_step(self, indices: list[int]) -> dict[str, float]:
        """One optimisation step on the samples ``indices`` from the token cache (the scene encoder frozen)."""
        tokens, centres, trajectory = self.token_cache.batch(indices)
        self.model.train()
        return self.apply(cached_loss(self.model, tokens, centres, trajectory, self.gen, self.tc.noise_draws))

    def encoder_frozen_at(self, step_count: int) -> bool:
        """Whether the step after ``step_count`` completed ones is a cached one (``train.token_cache_steps``)."""
        tc = self.tc
        return bool(tc.token_cache_steps) and step_count % (tc.encoder_train_steps + tc.token_cache_steps) >= tc.encoder_train_steps

    def cycle_step(self) -> dict[str, float]:
        """The next step of the token-cache cycle: an ordinary one or a cached one (refreshing the cache first
        when ordinary steps changed the encoder); the data order is the same as the ordinary loop's."""
        step = self.step_count
        if not self.encoder_frozen_at(step):
            if self._batches is None:
                self._batches, self._indices = iter(self.make_loader(step)), None
            self.token_cache.mark_stale()
            return self.step(next(self._batches))
        if self.token_cache.stale:
            start = time.perf_counter()
            self.token_cache.refresh(self.model)
            if self.is_main:
                print(f"token cache of {len(self.token_cache)} samples computed at step {step} in "
                      f"{time.perf_counter() - start:.1f} s", flush=True)
        if self._indices is None:
            self._indices, self._batches = iter(self.make_sampler(step)), None
        return self.cached_step(next(self._indices))

    def apply(self, loss: torch.Tensor) -> dict[str, float]:
        """Backward of ``loss``, clipping, the learning rate of the step, Adam, the EMA; returns loss and grad norm."""
        tc = self.tc
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = torch.nn.utils.clip_grad_norm_(self.model.parameters(), tc.grad_clip)
        for group in self.optimizer.param_groups:
            group["lr"] = self.learning_rate(self.step_count + 1)
        self.optimizer.step()
        self.step_count += 1
        self.ema.update(self.model, self.step_count)
        self.samples_seen += tc.batch_size * self.world
        return {"loss": loss.item(), "grad_norm": float(grad_norm)}

    def validate(self) -> dict[str, Any]:
        self.ema.copy_to(self.eval_model)
        return evaluate(self.eval_model, self.val_loader, self.tc.val_batches, self.tc.seed + 12345, self.device,
                        self.cfg.tasks)

    def wall_time(self) -> float:
        return round(self.wall_before + time.perf_counter() - self.t_start, 1)

    def cpu_time(self) -> float:
        """Process CPU seconds over every resumed run (with one torch thread: the compute the run got)."""
        return round(self.cpu_before + time.process_time() - self.cpu_start, 1)

    def state(self, include_moments: bool) -> TrainState:
        gens = [self.gen.get_state()]
        if self.distributed:
            gathered: list[Any] = [None] * self.world
            dist.all_gather_object(gathered, self.gen.get_state().cpu())
            gens = gathered
        return TrainState(self.model.state_dict(), self.ema.state_dict(), gens, self.step_count, self.samples_seen,
                          self.wall_time(), self.cfg.model_config.to_dict(), self.data_hash, self.warmup_from,
                          self.optimizer.state_dict() if include_moments else None,
                          {"cpu_time_s": self.cpu_time()})

    def save(self, final: bool = False) -> Path:
        """A checkpoint in out_dir (always with the moments); the state in ``state_dir`` too when due or ``final``."""
        tc = self.tc
        path = self.out_dir / "checkpoints" / f"step_{self.step_count:08d}"
        state = self.state(include_moments=True)
        if self.is_main:
            tmp = path.with_name(path.name + ".tmp")
            shutil.rmtree(tmp, ignore_errors=True)
            self.ema.copy_to(self.eval_model)  # every key of the state dict: the EMA holds buffers too
            meta = {**self.base_meta, "steps": self.step_count, "samples_seen": self.samples_seen,
                    "epochs": self.samples_seen / len(self.train_ds), "wall_time_s": state.wall_time_s,
                    "cpu_time_s": state.extra["cpu_time_s"],
                    "final_losses": {"train": self.last.get("loss"), **self.val}, "created_unix": int(time.time())}
            save_checkpoint(tmp, self.eval_model, meta)
            save_state(tmp, state)
            shutil.rmtree(path, ignore_errors=True)
            tmp.rename(path)
            link = self.out_dir / "final"
            if link.is_symlink() or link.exists():
                link.unlink()
            link.symlink_to(Path("checkpoints") / path.name)
            for old in sorted((self.out_dir / "checkpoints").glob("step_*"))[:-tc.keep_checkpoints]:
                shutil.rmtree(old, ignore_errors=True)
            due = time.perf_counter() - self.last_state_write >= 60.0 * tc.state_every_min
            if tc.state_dir and (due or final):
                self.write_committed_state(state)
        if self.distributed:
            dist.barrier()
        return path

    def write_committed_state(self, state: TrainState) -> Path:
        """``state`` into ``train.state_dir``, with Adam's moments only if the whole stays within ``state_max_mb``."""
        size = tensor_bytes(state.model) + tensor_bytes(state.ema)
        moments = sum(tensor_bytes({k: v for k, v in s.items() if k != "step"})
                      for s in self.optimizer.state_dict()["state"].values())
        if size + moments > self.tc.state_max_mb * 2**20:
            state = dataclasses.replace(state, optimizer=None)
        path = save_state(Path(self.tc.state_dir), state)
        self.last_state_write = time.perf_counter()
        kept = "with" if state.has_moments else "without"
        print(f"training state at step {self.step_count} written to {path} ({kept} optimiser moments)", flush=True)
        return path

    # ------------------------------------------------------------------ the loop
    def log(self, record: dict[str, Any]) -> None:
        if self.is_main:
            with (self.out_dir / "metrics.jsonl").open("a") as f:
                f.write(json.dumps(record) + "\n")

    def run(self) -> dict[str, Any]:
        """Train up to ``train.max_steps``; returns the final metadata (every rank gets its own)."""
        tc, device = self.tc, self.device
        self.t_start = self.last_state_write = time.perf_counter()
        self.cpu_start = time.process_time()
        pbar = tqdm(total=tc.max_steps, initial=self.step_count, disable=not (self.is_main and tc.progress),
                    dynamic_ncols=True, mininterval=1.0 if os.isatty(2) else 30.0, desc="train")
        window_loss, window_n, window_t = 0.0, 0, time.perf_counter()
        stopped = False
        with _Stop() as stop:
            batches = iter(self.loader) if self.token_cache is None else None
            while self.step_count < tc.max_steps:
                out = self.step(next(batches)) if batches is not None else self.cycle_step()
                step = self.step_count
                window_loss += out["loss"]
                window_n += 1
                pbar.update(1)
                if step % tc.log_every == 0 or step == tc.max_steps:
                    mean = torch.tensor([window_loss / window_n], device=device)
                    if self.distributed:
                        dist.all_reduce(mean)
                        mean /= self.world
                    now = time.perf_counter()
                    rate = window_n * tc.batch_size * self.world / (now - window_t)
                    self.last = {"step": step, "loss": mean.item(), "grad_norm": out["grad_norm"],
                                 "samples_per_s": round(rate, 2), "wall_s": round(self.wall_before + now - self.t_start, 1),
                                 "cpu_s": self.cpu_time()}
                    self.log(self.last)
                    pbar.set_postfix(loss=f"{self.last['loss']:.4f}", samples_s=f"{rate:.1f}")
                    if self.is_main and not os.isatty(2):
                        print(f"step {step} loss {self.last['loss']:.4f} grad {out['grad_norm']:.3f} samples/s {rate:.1f}",
                              flush=True)
                    window_loss, window_n, window_t = 0.0, 0, time.perf_counter()
                if step % tc.val_every == 0 or step == tc.max_steps:
                    if self.is_main:
                        self.val = self.validate()
                        self.log({"step": step, "wall_s": self.wall_time(),
                                  "cpu_s": self.cpu_time(), **self.val})
                        print(f"step {step} " + " ".join(f"{k} {v:.4f}" for k, v in self.val.items() if k != "val_samples"),
                              flush=True)
                    if self.distributed:
                        dist.barrier()
                flag = torch.tensor([1.0 if stop.requested else 0.0])
                if self.distributed:
                    dist.all_reduce(flag)
                last = step == tc.max_steps or flag.item() > 0
                if step % tc.ckpt_every == 0 or last:
                    self.save(final=last)
                if flag.item() > 0:
                    stopped = True
                    if self.is_main:
                        print(f"interrupted: checkpoint at step {step}; run again with the same config to resume", flush=True)
                    break
        pbar.close()
        return self.finish(stopped)

    def finish(self, stopped: bool) -> dict[str, Any]:
        result = {**self.base_meta, "steps": self.step_count, "stopped_early": stopped,
                  "final_losses": {"train": self.last.get("loss"), **self.val}, "wall_time_s": self.wall_time()}
        if self.distributed:
            hashes: list[Any] = [None] * self.world
            dist.all_gather_object(hashes, params_sha256(self.model))
            result["ddp"] = {"param_sha256_per_rank": hashes, "ranks_agree": len(set(hashes)) == 1}
            if self.is_main:
                (self.out_dir / "ddp_check.json").write_text(json.dumps(result["ddp"], indent=2) + "\n")
            dist.barrier()
            dist.destroy_process_group()
        return result


def train(cfg: RunConfig, resume: bool = True, allow_new_data: bool = False) -> dict[str, Any]:
    """Run (or resume) training; returns the final metadata dict (rank 0; other ranks get theirs too)."""
    return Trainer(cfg, resume, allow_new_data).run()
