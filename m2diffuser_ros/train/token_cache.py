"""Training with the scene encoder frozen: its tokens computed once per sample, the denoiser trained on them.

The scene encoder (PointNet++) and the data loading behind it (points, FPS/kNN grouping, gripper points)
cost about half of a default training step; while the encoder's weights do not change, its output for a
sample does not either. ``TokenCache`` holds, for every training sample, the encoder's tokens (M, d) and
centres (M, 3) and the sample's trajectory (H, 10), computed by ``refresh`` (encoder forward without
gradients over the whole split); ``cached_loss`` is ``DiffusionModel.loss`` on those tokens. The trainer
(``train.token_cache_steps``) alternates ``encoder_train_steps`` ordinary steps with ``token_cache_steps``
cached ones, refreshing the cache after every stretch of ordinary steps.
"""

from __future__ import annotations

import torch
from torch.utils.data import DataLoader, Dataset

from ..diffusion.model import DiffusionModel
from ..diffusion.network import SceneEncoding


def cached_loss(model: DiffusionModel, tokens: torch.Tensor, centres: torch.Tensor, trajectory: torch.Tensor,
                generator: torch.Generator | None = None, noise_draws: int = 1) -> torch.Tensor:
    """``DiffusionModel.loss`` (mean) from the scene encoder's output: tokens (B, M, d), centres (B, M, 3),
    trajectory (B, H, 10) in joint units. Draws t and ε from ``generator`` in the same order as ``loss``, so
    with the tokens of the current encoder it returns the same value."""
    if noise_draws < 1:
        raise ValueError(f"noise_draws must be >= 1, got {noise_draws}")
    x0 = model.normalizer.normalize(trajectory).repeat_interleave(noise_draws, 0)
    B = x0.shape[0]
    t = torch.randint(0, model.schedule.num_steps, (B,), generator=generator, device=x0.device)
    noise = torch.randn(x0.shape, generator=generator, device=x0.device, dtype=x0.dtype)
    x_t = model.schedule.q_sample(x0, t, noise)
    net = model.net
    scene = SceneEncoding(tokens, centres, [blk.scene_kv(tokens) for blk in net.blocks])
    first = 0
    if model.config.diffusion.inpaint_q0_in_training:
        x_t = torch.cat([x0[:, :1], x_t[:, 1:]], 1)
        first = 1
    eps = net(x_t, t, scene)
    return (eps[:, first:] - noise[:, first:]).square().mean()


def _grouping(batch: dict[str, torch.Tensor]) -> dict[str, torch.Tensor] | None:
    return {k: v for k, v in batch.items() if k.startswith(("center", "neighbours"))} or None


class TokenCache:
    """Per training sample: encoder tokens (N, M, d), centres (N, M, 3), trajectory (N, H, 10), all float32.

    ``stale`` is True until ``refresh`` and again after ``mark_stale`` (the encoder's weights changed).
    """

    def __init__(self, dataset: Dataset, batch_size: int = 32, device: torch.device | str = "cpu"):
        self.dataset, self.batch_size, self.device = dataset, batch_size, torch.device(device)
        self.tokens: torch.Tensor | None = None
        self.centres: torch.Tensor | None = None
        self.trajectory: torch.Tensor | None = None
        self.stale = True
        self.refreshes = 0

    def __len__(self) -> int:
        return len(self.dataset)

    def mark_stale(self) -> None:
        self.stale = True

    @torch.no_grad()
    def refresh(self, model: DiffusionModel) -> None:
        """Encode every sample of the dataset with ``model``'s scene encoder (in index order, no gradients)."""
        loader = DataLoader(self.dataset, batch_size=self.batch_size, shuffle=False, num_workers=0)
        encoder, start = model.net.scene_encoder, 0
        for batch in loader:
            points, segments = batch["points"].to(self.device), batch["segments"].to(self.device)
            grouping = _grouping({k: v.to(self.device) for k, v in batch.items() if isinstance(v, torch.Tensor)})
            tokens, centres = encoder(points, segments, grouping)
            if self.tokens is None:
                n = len(self.dataset)
                self.tokens = tokens.new_empty((n, *tokens.shape[1:]))
                self.centres = centres.new_empty((n, *centres.shape[1:]))
                self.trajectory = torch.empty((n, *batch["trajectory"].shape[1:]), device=self.device)
            end = start + len(points)
            self.tokens[start:end] = tokens
            self.centres[start:end] = centres
            self.trajectory[start:end] = batch["trajectory"].to(self.device)
            start = end
        if start != len(self.dataset):
            raise RuntimeError(f"token cache refresh saw {start} samples of a dataset of {len(self.dataset)}")
        self.stale = False
        self.refreshes += 1

    def batch(self, indices: list[int]) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """(tokens (B, M, d), centres (B, M, 3), trajectory (B, H, 10)) of the samples ``indices``."""
        if self.stale or self.tokens is None:
            raise RuntimeError("the token cache is stale: refresh it with the current encoder first")
        idx = torch.as_tensor(indices, dtype=torch.long, device=self.device)
        return self.tokens[idx], self.centres[idx], self.trajectory[idx]
