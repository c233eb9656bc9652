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
from assistron.policies.state.config import StatePriorConfig

PAD_T_MAX = 0.999
"""``1 - t`` is floored at ``1 - PAD_T_MAX`` in the padded dims' velocity (finite at t = 1)."""


@dataclass
class StateFeatures:
    """Encoded observations: ``cond`` (B, width), broadcast over chunks by :meth:`expand`."""

    cond: Tensor

    @property
    def batch(self) -> int:
        """Number of observations encoded."""
        return int(self.cond.shape[0])

    def expand(self, batch: int) -> StateFeatures:
        """Broadcast a single observation to ``batch`` chunks (no copy)."""
        if batch == self.batch:
            return self
        if self.batch != 1:
            raise ValueError(
                f"features of {self.batch} observations cannot drive a batch of {batch} chunks; "
                "encode one observation per chunk or one observation for all"
            )
        return StateFeatures(self.cond.expand(batch, -1))


class _Block(nn.Module):
    """Residual MLP block with adaLN-zero (shift, scale, gate from the conditioning)."""

    def __init__(self, width: int, hidden: int) -> None:
        super().__init__()
        self.norm = nn.LayerNorm(width, elementwise_affine=False)
        self.fc1 = nn.Linear(width, hidden)
        self.fc2 = nn.Linear(hidden, width)
        self.mod = nn.Linear(width, 3 * width)
        nn.init.zeros_(self.mod.weight)
        nn.init.zeros_(self.mod.bias)

    def forward(self, x: Tensor, c: Tensor) -> Tensor:
        shift, scale, gate = self.mod(c).chunk(3, dim=-1)
        h = self.norm(x) * (1.0 + scale) + shift
        return x + gate * self.fc2(F.gelu(self.fc1(h), approximate="tanh"))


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

    def velocity(self, encoded: StateFeatures, a_t: Tensor, t: float | Tensor) -> Tensor:
        """Velocity ``v(a_t, t)`` (B, H, D) in the paper's convention, differentiable in a_t."""
        lay = self.cfg.layout
        b = a_t.shape[0]
        f = encoded.expand(b)
        t_vec = torch.as_tensor(t, dtype=a_t.dtype, device=a_t.device).reshape(-1)
        if t_vec.numel() == 1:
            t_vec = t_vec.expand(b)
        temb = sinusoidal_embedding(
            t_vec, self.cfg.time_embed_dim, self.cfg.min_period, self.cfg.max_period
        )
        c = F.silu(self.time_mlp(temb.to(a_t.dtype)) + f.cond)
        executed = a_t[..., : lay.executed_dims]
        x = self.action_in(executed.reshape(b, -1))
        for block in self.blocks:
            x = block(x, c)
        shift, scale = self.final_mod(c).chunk(2, dim=-1)
        v_exec = self.action_out(self.final_norm(x) * (1.0 + scale) + shift)
        v_exec = v_exec.view(b, lay.horizon, lay.executed_dims)
        if lay.action_dim == lay.executed_dims:
            return v_exec
        remaining = (1.0 - t_vec.clamp(max=PAD_T_MAX)).to(a_t.dtype)[:, None, None]
        v_pad = -a_t[..., lay.executed_dims :] / remaining
        return torch.cat([v_exec, v_pad], dim=-1)


def count_parameters(module: nn.Module) -> int:
    """Number of parameters of ``module``."""
    return sum(p.numel() for p in module.parameters())


def model_parameter_count(cfg: StatePriorConfig) -> int:
    """Parameters of ``StateFlowModel(cfg)`` from the config alone (a loader refuses a config
    far larger than the weights it comes with before building it; checked against the real
    model in ``tests/policies/test_state_prior.py``)."""
    w, hidden = cfg.width, max(1, int(cfg.width * cfg.mlp_ratio))
    lin = lambda i, o: i * o + o  # noqa: E731
    block = lin(w, hidden) + lin(hidden, w) + lin(w, 3 * w)
    return (
        lin(cfg.text_dim, cfg.text_hidden)
        + lin(cfg.feature_dim + cfg.text_hidden, w) + lin(w, w)
        + lin(cfg.time_embed_dim, w) + lin(w, w)
        + lin(cfg.chunk_dim, w)
        + cfg.depth * block
        + lin(w, 2 * w) + lin(w, cfg.chunk_dim)
    )  # fmt: skip
