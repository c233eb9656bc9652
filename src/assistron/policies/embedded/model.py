"""Network of the embedded policy: observation prefix encoder + flow-matching action expert.

A pi0-like split (Black et al. 2024; paper Sec. 2 uses pi0.5): the observation prefix (images,
state, instruction) is encoded once per chunk and cached as per-layer keys/values; the action
expert is a small transformer over the H action tokens that attends to [prefix; actions] and is
conditioned on the flow time by adaLN-zero. The velocity is in the paper's convention
(``t=0`` noise, ``t=1`` data, ``v = a1 - eps``) and is differentiable in ``a_t``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from assistron.policies.embedded.config import EmbeddedPolicyConfig
from assistron.policies.flow_base import CondFeatures


@dataclass
class ObsFeatures(CondFeatures):
    """Cached observation prefix (like pi0's KV cache) for a batch of ``batch`` observations.

    ``keys[l]`` / ``values[l]``: (B, heads, P, head_dim) prefix keys/values of expert layer l;
    ``cond``: (B, width) global conditioning (instruction + state) added to the time embedding;
    ``batch`` and ``expand`` from :class:`~assistron.policies.flow_base.CondFeatures`.
    """

    keys: list[Tensor]
    values: list[Tensor]
    cond: Tensor

    def broadcast(self, batch: int) -> ObsFeatures:
        """The single observation's tensors expanded to ``batch`` (no copy)."""
        return ObsFeatures(
            [k.expand(batch, -1, -1, -1) for k in self.keys],
            [v.expand(batch, -1, -1, -1) for v in self.values],
            self.cond.expand(batch, -1),
        )


def sinusoidal_embedding(t: Tensor, dim: int, min_period: float, max_period: float) -> Tensor:
    """pi0's sine-cosine embedding of a scalar time per row: (B,) -> (B, dim)."""
    fraction = torch.linspace(0.0, 1.0, dim // 2, dtype=torch.float32, device=t.device)
    period = min_period * (max_period / min_period) ** fraction
    x = t.float()[:, None] * (2.0 * math.pi / period)[None]
    return torch.cat([torch.sin(x), torch.cos(x)], dim=-1)


class _ConvStage(nn.Module):
    """Stride-2 conv + residual conv, GroupNorm, SiLU, FiLM from the instruction (RT-1 style)."""

    def __init__(self, c_in: int, c_out: int, text_dim: int) -> None:
        super().__init__()
        groups = math.gcd(8, c_out)
        self.down = nn.Conv2d(c_in, c_out, 3, stride=2, padding=1)
        self.n1 = nn.GroupNorm(groups, c_out)
        self.conv = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.n2 = nn.GroupNorm(groups, c_out)
        self.film = nn.Linear(text_dim, 2 * c_out)
        nn.init.zeros_(self.film.weight)
        nn.init.zeros_(self.film.bias)

    def forward(self, x: Tensor, text: Tensor) -> Tensor:
        x = F.silu(self.n1(self.down(x)))
        gamma, beta = self.film(text)[:, :, None, None].chunk(2, dim=1)
        y = self.n2(self.conv(x)) * (1.0 + gamma) + beta
        return x + F.silu(y)


class VisionTrunk(nn.Module):
    """Small conv encoder trained from scratch: (B, 3, s, s) -> (B, (s/16)^2, width) tokens."""

    def __init__(self, cfg: EmbeddedPolicyConfig) -> None:
        super().__init__()
        chans = (3, *cfg.vision_channels)
        self.stages = nn.ModuleList(
            _ConvStage(chans[i], chans[i + 1], cfg.text_dim) for i in range(4)
        )
        self.proj = nn.Linear(chans[-1], cfg.width)
        self.pos = nn.Parameter(torch.randn(cfg.tokens_per_camera, cfg.width) * 0.02)

    def forward(self, image: Tensor, text: Tensor) -> Tensor:
        x = image
        for stage in self.stages:
            x = stage(x, text)
        return self.proj(x.flatten(2).transpose(1, 2)) + self.pos


class _PrefixLayer(nn.Module):
    """Pre-LN transformer layer mixing the prefix tokens (vision, state, text)."""

    def __init__(self, width: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.attn = nn.MultiheadAttention(width, heads, batch_first=True)
        self.n1 = nn.LayerNorm(width)
        self.n2 = nn.LayerNorm(width)
        hidden = int(width * mlp_ratio)
        self.mlp = nn.Sequential(nn.Linear(width, hidden), nn.GELU(), nn.Linear(hidden, width))

    def forward(self, x: Tensor) -> Tensor:
        h = self.n1(x)
        x = x + self.attn(h, h, h, need_weights=False)[0]
        return x + self.mlp(self.n2(x))


class _ExpertLayer(nn.Module):
    """Action-expert layer: adaLN-zero, attention to [prefix; actions], MLP (DiT / pi0.5 style)."""

    def __init__(self, width: int, heads: int, mlp_ratio: float) -> None:
        super().__init__()
        self.heads = heads
        self.n1 = nn.LayerNorm(width, elementwise_affine=False)
        self.n2 = nn.LayerNorm(width, elementwise_affine=False)
        self.qkv = nn.Linear(width, 3 * width)
        self.prefix_norm = nn.LayerNorm(width)
        self.prefix_kv = nn.Linear(width, 2 * width)
        self.out = nn.Linear(width, width)
        hidden = int(width * mlp_ratio)
        self.fc1 = nn.Linear(width, hidden)
        self.fc2 = nn.Linear(hidden, width)

    def _heads(self, x: Tensor) -> Tensor:
        b, n, w = x.shape
        return x.view(b, n, self.heads, w // self.heads).transpose(1, 2)

    def prefix_cache(self, prefix: Tensor) -> tuple[Tensor, Tensor]:
        """Keys/values (B, heads, P, head_dim) of the prefix for this layer."""
        k, v = self.prefix_kv(self.prefix_norm(prefix)).chunk(2, dim=-1)
        return self._heads(k), self._heads(v)

    def forward(self, x: Tensor, mod: Sequence[Tensor], pk: Tensor, pv: Tensor) -> Tensor:
        shift1, scale1, gate1, shift2, scale2, gate2 = mod
        h = self.n1(x) * (1.0 + scale1) + shift1
        q, k, v = (self._heads(y) for y in self.qkv(h).chunk(3, dim=-1))
        a = F.scaled_dot_product_attention(q, torch.cat([pk, k], 2), torch.cat([pv, v], 2))
        b, n, w = x.shape
        x = x + gate1 * self.out(a.transpose(1, 2).reshape(b, n, w))
        h = self.n2(x) * (1.0 + scale2) + shift2
        return x + gate2 * self.fc2(F.gelu(self.fc1(h), approximate="tanh"))


class EmbeddedFlowModel(nn.Module):
    """Language+vision-conditioned flow-matching action-chunk model (stand-in for pi0.5).

    ``encode(images, state, text) -> ObsFeatures`` once per observation, then
    ``velocity(features, a_t, t)`` for each Euler step; ``a_t`` is (B, H, D) normalized actions.
    """

    def __init__(self, cfg: EmbeddedPolicyConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w, lay = cfg.width, cfg.layout
        self.vision = nn.ModuleDict({c: VisionTrunk(cfg) for c in cfg.cameras})
        self.camera_embed = nn.Parameter(torch.randn(len(cfg.cameras), w) * 0.02)
        self.state_proj = nn.Sequential(nn.Linear(cfg.state_dim, w), nn.SiLU(), nn.Linear(w, w))
        self.text_proj = nn.Linear(cfg.text_dim, w)
        self.prefix_layer = _PrefixLayer(w, cfg.heads, cfg.mlp_ratio)
        self.cond_text = nn.Linear(cfg.text_dim, w)
        self.cond_state = nn.Linear(cfg.state_dim, w)
        self.time_mlp = nn.Sequential(nn.Linear(cfg.time_embed_dim, w), nn.SiLU(), nn.Linear(w, w))
        self.action_in = nn.Linear(lay.action_dim, w)
        self.action_pos = nn.Parameter(torch.randn(lay.horizon, w) * 0.02)
        self.layers = nn.ModuleList(
            _ExpertLayer(w, cfg.heads, cfg.mlp_ratio) for _ in range(cfg.depth)
        )
        self.modulation = nn.Linear(w, (6 * cfg.depth + 2) * w)
        self.final_norm = nn.LayerNorm(w, elementwise_affine=False)
        self.action_out = nn.Linear(w, lay.action_dim)
        for layer in (self.modulation, self.action_out):  # adaLN-zero: start as identity blocks
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def encode(self, images: dict[str, Tensor], state: Tensor, text: Tensor) -> ObsFeatures:
        """Prefix cache from preprocessed images (B, 3, s, s) per camera, normalized state
        (B, state_dim) and instruction embeddings (B, text_dim)."""
        tokens = [
            self.vision[c](images[c], text) + self.camera_embed[i]
            for i, c in enumerate(self.cfg.cameras)
        ]
        tokens.append(self.state_proj(state)[:, None])
        tokens.append(self.text_proj(text)[:, None])
        prefix = self.prefix_layer(torch.cat(tokens, dim=1))
        keys, values = zip(*(layer.prefix_cache(prefix) for layer in self.layers), strict=True)
        cond = self.cond_text(text) + self.cond_state(state)
        return ObsFeatures(list(keys), list(values), cond)

    def velocity(self, features: ObsFeatures, a_t: Tensor, t: float | Tensor) -> Tensor:
        """Velocity ``v(a_t, t)`` (B, H, D) in the paper's convention, differentiable in a_t."""
        b = a_t.shape[0]
        f = features.expand(b)
        t_vec = torch.as_tensor(t, dtype=a_t.dtype, device=a_t.device).reshape(-1)
        if t_vec.numel() == 1:
            t_vec = t_vec.expand(b)
        temb = sinusoidal_embedding(
            t_vec, self.cfg.time_embed_dim, self.cfg.min_period, self.cfg.max_period
        )
        c = F.silu(self.time_mlp(temb) + f.cond)
        mods = self.modulation(c)[:, None].chunk(6 * self.cfg.depth + 2, dim=-1)
        x = self.action_in(a_t) + self.action_pos
        for i, layer in enumerate(self.layers):
            x = layer(x, mods[6 * i : 6 * i + 6], f.keys[i], f.values[i])
        shift, scale = mods[-2], mods[-1]
        return self.action_out(self.final_norm(x) * (1.0 + scale) + shift)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())
