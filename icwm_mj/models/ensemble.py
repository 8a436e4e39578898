"""Grouped (batched) layers: many small networks evaluated in one batched matmul.

Every world model here is built from these layers with a leading *group* axis ``G = K * m``: ``K``
ensemble members, each made of ``m`` sub-networks (``m = 1`` for the input gate, ``m = d_s`` for the
matrix gate, one network per output variable). One ``torch.baddbmm`` evaluates all of them, so an
ensemble of K models (or d_s per-output networks) trains in one pass instead of K (or d_s) passes.

Member ``k`` draws its initial weights only from its own generator, so its initialization (and,
with the per-member shuffling of :mod:`icwm_mj.models.train`, its whole training run) does not
depend on how many other members are trained beside it.
"""

from __future__ import annotations

import math
from typing import Sequence

import torch
from torch import nn


def _uniform(generators: Sequence[torch.Generator], m: int, shape: tuple[int, ...], bound: float) -> torch.Tensor:
    """``(K * m, *shape)`` uniform(-bound, bound) draws, member k's block from ``generators[k]``."""
    draws = [torch.rand((m, *shape), generator=g) for g in generators]
    return (torch.cat(draws, dim=0) * 2.0 - 1.0) * bound


class GroupedLinear(nn.Module):
    """``G`` independent affine maps ``(G, B, in) -> (G, B, out)``, initialized like ``nn.Linear``.

    Args:
        generators: one torch.Generator per ensemble member (K of them).
        m: sub-networks per member, so ``G = K * m``.
        weight_mask: optional ``(in, out)`` values in [0, 1] multiplied into every group's weight.
    """

    def __init__(self, generators: Sequence[torch.Generator], m: int, in_features: int, out_features: int,
                 bias: bool = True, weight_mask: torch.Tensor | None = None) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(in_features)
        self.weight = nn.Parameter(_uniform(generators, m, (in_features, out_features), bound))
        self.bias = nn.Parameter(_uniform(generators, m, (1, out_features), bound)) if bias else None
        self.register_buffer("weight_mask", weight_mask)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        w = self.weight if self.weight_mask is None else self.weight * self.weight_mask
        if self.bias is None:
            return torch.bmm(x, w)
        return torch.baddbmm(self.bias, x, w)


class GroupedMLP(nn.Module):
    """``G`` ReLU MLPs with layer sizes ``sizes`` (``[in, h1, ..., out]``), batched over groups."""

    def __init__(self, generators: Sequence[torch.Generator], m: int, sizes: Sequence[int]) -> None:
        super().__init__()
        self.layers = nn.ModuleList(GroupedLinear(generators, m, a, b) for a, b in zip(sizes[:-1], sizes[1:]))

    def forward(self, x: torch.Tensor, gate: torch.Tensor | None = None) -> torch.Tensor:
        """``x``: ``(G, B, in)``; or, with a per-output ``gate`` ``(in, m)``, each member's inputs
        ``(K, B, in)``, shared by its m groups, group j seeing ``x ⊙ gate[:, j]``. The gate is folded
        into the first layer's weights (``(x ⊙ γ_j) W_j = x (diag(γ_j) W_j)``), so the first layer is one
        ``(B, in) × (in, m·h)`` matmul per member instead of m gated copies of the input."""
        start = 0
        if gate is not None:
            x, start = torch.relu(self._gated_first(x, gate)), 1
        for i, layer in enumerate(self.layers[start:], start):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu(x)
        return x

    def _gated_first(self, x: torch.Tensor, gate: torch.Tensor) -> torch.Tensor:
        first = self.layers[0]
        (k, b, d_in), m = x.shape, gate.shape[1]
        h = first.weight.shape[-1]
        w = first.weight.view(k, m, d_in, h) * gate.T.reshape(1, m, d_in, 1)
        w = w.permute(0, 2, 1, 3).reshape(k, d_in, m * h)
        bias = first.bias.view(k, m, 1, h).permute(0, 2, 1, 3).reshape(k, 1, m * h)
        y = torch.baddbmm(bias, x, w)                                   # (K, B, m * h)
        return y.view(k, b, m, h).permute(0, 2, 1, 3).reshape(k * m, b, h)


class GroupedLSTMCell(nn.Module):
    """``G`` LSTM cells (gate order i, f, g, o as ``nn.LSTMCell``), batched over groups."""

    def __init__(self, generators: Sequence[torch.Generator], m: int, in_features: int, hidden: int) -> None:
        super().__init__()
        self.hidden = hidden
        bound = 1.0 / math.sqrt(hidden)
        self.weight = nn.Parameter(_uniform(generators, m, (in_features + hidden, 4 * hidden), bound))
        self.bias = nn.Parameter(_uniform(generators, m, (1, 4 * hidden), bound))

    def forward(self, x: torch.Tensor, h: torch.Tensor, c: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        gates = torch.baddbmm(self.bias, torch.cat([x, h], dim=-1), self.weight)
        i, f, g, o = gates.chunk(4, dim=-1)
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        return h, c


def member_generators(seed: int, n_members: int) -> list[torch.Generator]:
    """One CPU generator per member, member ``k`` seeded with ``seed + k``."""
    return [torch.Generator().manual_seed(seed + k) for k in range(n_members)]


def to_groups(x: torch.Tensor, m: int) -> torch.Tensor:
    """Per-member inputs ``(K, B, ...)`` (or per-output ``(K, B, m, ...)`` when m > 1) to ``(K*m, B, ...)``."""
    if m == 1:
        return x
    k, b = x.shape[:2]
    return x.movedim(2, 1).reshape(k * m, b, *x.shape[3:])


def from_groups(y: torch.Tensor, n_members: int, m: int) -> torch.Tensor:
    """Group outputs ``(K*m, B, out)`` back to ``(K, B, m * out)`` (m per-output scalars when m > 1)."""
    if m == 1:
        return y
    g, b, out = y.shape
    return y.reshape(n_members, m, b, out).movedim(1, 2).reshape(n_members, b, m * out)
