"""The noise-prediction network ε_θ(τ_t, t, S) (paper Sec. II-F).

Trajectory tokens (a linear layer on each normalised waypoint plus a sinusoidal waypoint
embedding) pass ``num_layers`` blocks of FiLM-modulated self-attention over waypoints,
cross-attention to the scene tokens, and a FiLM-modulated feed-forward; a linear head gives ε
(H × 10). FiLM scales and shifts come from the sinusoidal diffusion-time embedding.

The scene is encoded once (``encode_scene``) into a ``SceneEncoding`` that also caches every
block's cross-attention keys and values; ``forward`` then runs for any number of trajectory
candidates per scene: a batch of B = S × C trajectories, candidates of one scene contiguous.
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

    def forward(self, x: torch.Tensor, temb: torch.Tensor, kv: tuple[torch.Tensor, torch.Tensor]) -> torch.Tensor:
        B, H, d = x.shape
        p = self.dropout if self.training else 0.0
        s1, b1, s3, b3 = self.film(temb).unsqueeze(1).chunk(4, -1)
        h = self.norm1(x) * (1 + s1) + b1
        q, k, v = (self._split(z) for z in self.qkv(h).chunk(3, -1))
        x = x + self.out1(self._merge(F.scaled_dot_product_attention(q, k, v, dropout_p=p)))
        # cross-attention: the C candidates of a scene share its keys/values, so fold them into the query length
        k2, v2 = kv
        S = k2.shape[0]
        q2 = self._split(self.q2(self.norm2(x)).reshape(S, (B // S) * H, d))
        att = self._merge(F.scaled_dot_product_attention(q2, k2, v2, dropout_p=p)).reshape(B, H, d)
        x = x + self.out2(att)
        h = self.norm3(x) * (1 + s3) + b3
        return x + self.ff(h)


class EpsilonNetwork(nn.Module):
    """ε_θ: normalised τ_t (B, H, 10), timestep indices t (B,), a SceneEncoding of S scenes (B = S × C) -> ε̂ (B, H, 10)."""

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

    def encode_scene(self, points: torch.Tensor, segments: torch.Tensor,
                     grouping: dict[str, torch.Tensor] | None = None) -> SceneEncoding:
        """Encode S scenes once: points (S, N, 3), segments (S, N), optional precomputed grouping."""
        tokens, centers = self.scene_encoder(points, segments, grouping)
        return SceneEncoding(tokens, centers, [blk.scene_kv(tokens) for blk in self.blocks])

    def forward(self, x_t: torch.Tensor, t: torch.Tensor, scene: SceneEncoding) -> torch.Tensor:
        cfg = self.config
        if x_t.ndim != 3 or x_t.shape[1:] != (cfg.horizon, cfg.dof):
            raise ValueError(f"x_t must be (B, {cfg.horizon}, {cfg.dof}), got {tuple(x_t.shape)}")
        if x_t.shape[0] % scene.num_scenes:
            raise ValueError(f"batch {x_t.shape[0]} is not a multiple of the {scene.num_scenes} encoded scenes")
        temb = self.time_mlp(sinusoidal_embedding(t.expand(x_t.shape[0]), cfg.d_model))
        x = self.traj_in(x_t) + self.waypoint_emb
        for blk, kv in zip(self.blocks, scene.kv):
            x = blk(x, temb, kv)
        return self.head(self.norm_out(x))


def count_parameters(module: nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())
