"""The noise-prediction network ε_θ(τ_t, t, S) (paper Sec. II-F).

Trajectory tokens (a linear layer on each normalised waypoint plus a sinusoidal waypoint
embedding) pass ``num_layers`` blocks of FiLM-modulated self-attention over waypoints,
cross-attention to the scene tokens, and a FiLM-modulated feed-forward; a linear head gives ε
(H × 10). FiLM scales and shifts come from the sinusoidal diffusion-time embedding.

The scene is encoded once (``encode_scene``) into a ``SceneEncoding`` that also caches every
block's cross-attention keys and values; ``forward`` then runs for any number of trajectory
candidates per scene: a batch of B = S × C trajectories, candidates of one scene contiguous.
When sampling (eval mode, no autograd) with one timestep for the whole batch, every block's FiLM
scales and shifts for that timestep are computed once and cached: they depend on t alone.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig
from .encoder import SceneEncoder


def sinusoidal_embedding(positions: torch.Tensor, dim: int, max_period: float = 10000.0) -> torch.Tensor:
    """(...,) positions -> (..., dim) [sin, cos] features (Vaswani et al.)."""
    half = dim // 2
    freqs = torch.exp(-math.log(max_period) * torch.arange(half, dtype=torch.float32, device=positions.device) / half)
    args = positions.float().unsqueeze(-1) * freqs
    return torch.cat([args.sin(), args.cos()], -1)


@dataclass
class SceneEncoding:
    """A scene encoded once per plan: tokens (S, M, d), centres (S, M, 3), per-block (k, v) (S, heads, M, hd)."""

    tokens: torch.Tensor
    centers: torch.Tensor
    kv: list[tuple[torch.Tensor, torch.Tensor]]

    @property
    def num_scenes(self) -> int:
        return self.tokens.shape[0]


class Block(nn.Module):
    def __init__(self, cfg: ModelConfig):
        super().__init__()
        d, self.heads = cfg.d_model, cfg.num_heads
        self.dropout = cfg.dropout
        self.film = nn.Linear(cfg.time_dim, 4 * d)  # scale/shift for the self-attention and feed-forward norms
        self.norm1 = nn.LayerNorm(d, elementwise_affine=False)
        self.qkv = nn.Linear(d, 3 * d)
        self.out1 = nn.Linear(d, d)
        self.norm2 = nn.LayerNorm(d)
        self.q2 = nn.Linear(d, d)
        self.kv2 = nn.Linear(d, 2 * d)
        self.out2 = nn.Linear(d, d)
        self.norm3 = nn.LayerNorm(d, elementwise_affine=False)
        self.ff = nn.Sequential(nn.Linear(d, cfg.ff_mult * d), nn.GELU(), nn.Dropout(cfg.dropout), nn.Linear(cfg.ff_mult * d, d))
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def _split(self, x: torch.Tensor) -> torch.Tensor:
        B, L, _ = x.shape
        return x.view(B, L, self.heads, -1).transpose(1, 2)

    def _merge(self, x: torch.Tensor) -> torch.Tensor:
        B, _, L, _ = x.shape
        return x.transpose(1, 2).reshape(B, L, -1)

    def scene_kv(self, tokens: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        k, v = self.kv2(tokens).chunk(2, -1)
        return self._split(k), self._split(v)

    def modulation(self, temb: torch.Tensor) -> torch.Tensor:
        """FiLM terms of the two modulated norms, temb (B, time_dim) -> (B, 1, 4d): [1 + s1, b1, 1 + s3, b3]."""
        s1, b1, s3, b3 = self.film(temb).unsqueeze(1).chunk(4, -1)
        return torch.cat([1 + s1, b1, 1 + s3, b3], -1)

    def forward(self, x: torch.Tensor, modulation: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        """x (B, H, d), modulation (B | 1, 1, 4d) from ``modulation``, kv: the scene's keys and values."""
        B, H, d = x.shape
        p = self.dropout if self.training else 0.0
        s1, b1, s3, b3 = modulation.chunk(4, -1)
        h = torch.addcmul(b1, self.norm1(x), s1)
        q, k, v = (self._split(z) for z in self.qkv(h).chunk(3, -1))
        if p == 0.0:  # the explicit softmax: 1.5x faster than the fused CPU kernel at 50 waypoints
            att = torch.softmax(q @ (k.transpose(-1, -2) * k.shape[-1] ** -0.5), -1) @ v
        else:
            att = F.scaled_dot_product_attention(q, k, v, dropout_p=p)
        x = x + self.out1(self._merge(att))
        # cross-attention: the C candidates of a scene share its keys/values, so fold them into the query length
        k2, v2 = kv
        S = k2.shape[0]
        q2 = self._split(self.q2(self.norm2(x)).reshape(S, (B // S) * H, d))
        att = self._merge(F.scaled_dot_product_attention(q2, k2, v2, dropout_p=p)).reshape(B, H, d)
        x = x + self.out2(att)
        return x + self.ff(torch.addcmul(b3, self.norm3(x), s3))


class EpsilonNetwork(nn.Module):
    """ε_θ: normalised τ_t (B, H, 10), timestep indices t (B,) or one int, a SceneEncoding of S scenes (B = S × C)
    -> ε̂ (B, H, 10)."""

    def __init__(self, config: ModelConfig | None = None):
        super().__init__()
        cfg = self.config = config or ModelConfig()
        d = cfg.d_model
        self.scene_encoder = SceneEncoder(cfg)
        self.traj_in = nn.Linear(cfg.dof, d)
        self.register_buffer("waypoint_emb", sinusoidal_embedding(torch.arange(cfg.horizon), d), persistent=False)
        self.time_mlp = nn.Sequential(nn.Linear(d, cfg.time_dim), nn.SiLU(), nn.Linear(cfg.time_dim, cfg.time_dim), nn.SiLU())
        self.blocks = nn.ModuleList(Block(cfg) for _ in range(cfg.num_layers))
        self.norm_out = nn.LayerNorm(d)
        self.head = nn.Linear(d, cfg.dof)
        self._modulation_cache: dict[tuple, list[torch.Tensor]] = {}

    def modulations(self, t: torch.Tensor | int, batch: int, like: torch.Tensor) -> list[torch.Tensor]:
        """Per block FiLM terms (B | 1, 1, 4d) of timestep indices t (B,), or of one index for the whole
        batch — cached per index when sampling (eval mode, no autograd). The cache key holds the version
        counters of the weights involved, so an optimizer step or load_state_dict invalidates it."""
        if not isinstance(t, int):
            return self._modulations(t.expand(batch))
        weights = (*self.time_mlp.parameters(), *(p for blk in self.blocks for p in blk.film.parameters()))
        key = (t, like.dtype, str(like.device), tuple(w._version for w in weights), tuple(w.data_ptr() for w in weights))
        cached = self._modulation_cache.get(key)
        if cached is not None:
            return cached
        out = self._modulations(torch.full((1,), t, dtype=torch.long, device=like.device))
        if not self.training and not torch.is_grad_enabled():
            if len(self._modulation_cache) > 4 * self.config.horizon:  # stale keys of older weights
                self._modulation_cache.clear()
            self._modulation_cache[key] = out
        return out

    def _modulations(self, t: torch.Tensor) -> list[torch.Tensor]:
        temb = self.time_mlp(sinusoidal_embedding(t, self.config.d_model))
        return [blk.modulation(temb) for blk in self.blocks]

    def encode_scene(self, points: torch.Tensor, segments: torch.Tensor,
                     grouping: dict[str, torch.Tensor] | None = None) -> SceneEncoding:
        """Encode S scenes once: points (S, N, 3), segments (S, N), optional precomputed grouping."""
        tokens, centers = self.scene_encoder(points, segments, grouping)
        return SceneEncoding(tokens, centers, [blk.scene_kv(tokens) for blk in self.blocks])

    def forward(self, x_t: torch.Tensor, t: torch.Tensor | int, scene: SceneEncoding) -> torch.Tensor:
        cfg = self.config
        if x_t.ndim != 3 or x_t.shape[1:] != (cfg.horizon, cfg.dof):
            raise ValueError(f"x_t must be (B, {cfg.horizon}, {cfg.dof}), got {tuple(x_t.shape)}")
        if x_t.shape[0] % scene.num_scenes:
            raise ValueError(f"batch {x_t.shape[0]} is not a multiple of the {scene.num_scenes} encoded scenes")
        x = self.traj_in(x_t) + self.waypoint_emb
        for blk, modulation, kv in zip(self.blocks, self.modulations(t, x_t.shape[0], x), scene.kv):
            x = blk(x, modulation, kv)
        return self.head(self.norm_out(x))


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
