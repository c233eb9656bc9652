"""Network of the privileged-state prior: observation encoder + residual-MLP flow velocity.

The observation (normalized features of :mod:`assistron.policies.state.features` and the
instruction embedding) is encoded once per chunk into a conditioning vector; the velocity of
the flattened executed chunk is a stack of adaLN-zero residual MLP blocks modulated by that
vector and the flow time (paper convention: ``t = 0`` noise, ``t = 1`` data, ``v = a1 - eps``),
differentiable in ``a_t``. The padded dims get the exact velocity of their all-zero training
target, ``-a_t / (1 - t)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn
from torch.nn import functional as F

from assistron.policies.embedded.model import sinusoidal_embedding
from assistron.policies.flow_base import CondFeatures
from assistron.policies.state.config import StatePriorConfig

PAD_T_MAX = 0.999
"""``1 - t`` is floored at ``1 - PAD_T_MAX`` in the padded dims' velocity (finite at t = 1)."""


@dataclass
class StateFeatures(CondFeatures):
    """Encoded observations: ``cond`` (B, width), broadcast over chunks by :meth:`expand`."""

    cond: Tensor

    def broadcast(self, batch: int) -> StateFeatures:
        """The single observation's conditioning expanded to ``batch`` (no copy)."""
        return StateFeatures(self.cond.expand(batch, -1))


class _Block(nn.Module):
    """Weights of one residual MLP block with adaLN-zero (shift, scale, gate from the
    conditioning): ``x + gate * fc2(gelu(fc1(LN(x) * (1 + scale) + shift)))``, applied in
    :meth:`StateFlowModel.velocity`."""

    def __init__(self, width: int, hidden: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.fc1 = nn.Linear(width, hidden)
        self.fc2 = nn.Linear(hidden, width)
        self.mod = nn.Linear(width, 3 * width)
        nn.init.zeros_(self.mod.weight)
        nn.init.zeros_(self.mod.bias)


class StateFlowModel(nn.Module):
    """Flow-matching action-chunk model conditioned on privileged state and the instruction.

    ``encode(features, text) -> StateFeatures`` once per observation, then
    ``velocity(encoded, a_t, t)`` per Euler step; ``a_t`` is (B, H, D) normalized actions.
    """

    def __init__(self, cfg: StatePriorConfig) -> None:
        super().__init__()
        self.cfg = cfg
        w = cfg.width
        hidden = max(1, int(w * cfg.mlp_ratio))
        self.text_in = nn.Linear(cfg.text_dim, cfg.text_hidden)
        self.obs_mlp = nn.Sequential(
            nn.Linear(cfg.feature_dim + cfg.text_hidden, w), nn.SiLU(), nn.Linear(w, w)
        )
        self.time_mlp = nn.Sequential(nn.Linear(cfg.time_embed_dim, w), nn.SiLU(), nn.Linear(w, w))
        self.action_in = nn.Linear(cfg.chunk_dim, w)
        self.blocks = nn.ModuleList(_Block(w, hidden) for _ in range(cfg.depth))
        self.final_norm = nn.LayerNorm(w, elementwise_affine=False)
        self.final_mod = nn.Linear(w, 2 * w)
        self.action_out = nn.Linear(w, cfg.chunk_dim)
        for layer in (self.final_mod, self.action_out):  # adaLN-zero: start at v = 0
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)

    def encode(self, features: Tensor, text: Tensor) -> StateFeatures:
        """Conditioning from normalized features (B, feature_dim) and instruction embeddings
        (B, text_dim)."""
        x = torch.cat([features, F.silu(self.text_in(text))], dim=-1)
        return StateFeatures(self.obs_mlp(x))

    def time_embedding(self, t_vec: Tensor) -> Tensor:
        """Sinusoidal embedding (B, time_embed_dim) of the flow times; one scalar time (the
        Euler grid repeats every chunk) is computed once and cached."""
        cfg = self.cfg
        if t_vec.numel() != 1 or t_vec.requires_grad:
            return sinusoidal_embedding(t_vec, cfg.time_embed_dim, cfg.min_period, cfg.max_period)
        key = float(t_vec)
        cache = self.__dict__.setdefault("_temb_cache", {})
        if key not in cache:
            if len(cache) > 4096:
                cache.clear()
            cache[key] = sinusoidal_embedding(
                t_vec.detach().float().reshape(1),
                cfg.time_embed_dim,
                cfg.min_period,
                cfg.max_period,
            )
        return cache[key]

    def velocity(self, encoded: StateFeatures, a_t: Tensor, t: float | Tensor) -> Tensor:
        """Velocity ``v(a_t, t)`` (B, H, D) in the paper's convention, differentiable in a_t.

        Written with functional calls on the modules' own weights (one chunk is 10 calls at
        batch 1, where module-call overhead rivals the arithmetic); same math as the modules.
        """
        lay = self.cfg.layout
        b = a_t.shape[0]
        f = encoded.expand(b)
        t_vec = torch.as_tensor(t, dtype=a_t.dtype, device=a_t.device).reshape(-1)
        temb = self.time_embedding(t_vec)
        if temb.shape[0] != b:
            temb = temb.expand(b, -1)
        lin1, _, lin2 = self.time_mlp
        h = F.linear(
            F.silu(F.linear(temb.to(a_t.dtype), lin1.weight, lin1.bias)), lin2.weight, lin2.bias
        )
        c = F.silu(h + f.cond)
        executed = a_t[..., : lay.executed_dims]
        x = F.linear(executed.reshape(b, -1), self.action_in.weight, self.action_in.bias)
        width = (x.shape[-1],)
        for blk in self.blocks:
            shift, scale, gate = F.linear(c, blk.mod.weight, blk.mod.bias).chunk(3, dim=-1)
            y = F.layer_norm(x, width) * (1.0 + scale) + shift
            y = F.gelu(F.linear(y, blk.fc1.weight, blk.fc1.bias), approximate="tanh")
            x = x + gate * F.linear(y, blk.fc2.weight, blk.fc2.bias)
        shift, scale = F.linear(c, self.final_mod.weight, self.final_mod.bias).chunk(2, dim=-1)
        y = F.layer_norm(x, width) * (1.0 + scale) + shift
        v_exec = F.linear(y, self.action_out.weight, self.action_out.bias)
        v_exec = v_exec.view(b, lay.horizon, lay.executed_dims)
        if lay.action_dim == lay.executed_dims:
            return v_exec
        remaining = (1.0 - t_vec.clamp(max=PAD_T_MAX)).to(a_t.dtype).reshape(-1, 1, 1)
        v_pad = -a_t[..., lay.executed_dims :] / remaining
        return torch.cat([v_exec, v_pad], dim=-1)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())


def model_parameter_count(cfg: StatePriorConfig) -> int:
    """Parameters of ``StateFlowModel(cfg)`` from the config alone (a loader refuses a config
    far larger than the weights it comes with before building it; checked against the real
    model in ``tests/policies/state/test_state_prior.py``)."""
    w, hidden = cfg.width, max(1, int(cfg.width * cfg.mlp_ratio))
    lin = lambda i, o: i * o + o  # noqa: E731
    block = lin(w, hidden) + lin(hidden, w) + lin(w, 3 * w)
    return (
        lin(cfg.text_dim, cfg.text_hidden)
        + lin(cfg.feature_dim + cfg.text_hidden, w)
        + lin(w, w)
        + lin(cfg.time_embed_dim, w)
        + lin(w, w)
        + lin(cfg.chunk_dim, w)
        + cfg.depth * block
        + lin(w, 2 * w)
        + lin(w, cfg.chunk_dim)
    )
