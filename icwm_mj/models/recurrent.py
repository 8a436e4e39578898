"""R-ICWM: masked inputs into an LSTM cell, unmasked memory, a 2-layer head (paper Appendix).

    ṽ_k = v_k ⊙ Γ  for k = t-τ, ..., t;   h_{k+1}, c_{k+1} = LSTMCell_32(ṽ_k, h_k, c_k);
    ŝ_{t+1} = MLP_2(h_{t+1})

The mask touches only the raw inputs; the hidden and cell states stay unmasked. With
``gate="matrix"`` there is one LSTM + head per output variable, batched as groups.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from icwm_mj.data import Transitions
from icwm_mj.models.base import WorldModel
from icwm_mj.models.ensemble import GroupedLSTMCell, GroupedMLP, from_groups, to_groups
from icwm_mj.models.errors import DatasetError
from icwm_mj.models.gates import apply_gate, output_groups


class RecurrentCore(nn.Module):
    """K gated LSTMs: ``(K, B, τ + 1, d_in)`` standardized frames -> ``(K, B, d_s)``."""

    def __init__(self, d_in: int, d_s: int, hidden: int, head_layers: int, gate: torch.Tensor | None,
                 generators: list[torch.Generator]) -> None:
        super().__init__()
        self.n_members = len(generators)
        self.m, out = output_groups(gate, d_s)
        self.register_buffer("gate", gate)
        self.cell = GroupedLSTMCell(generators, self.m, d_in, hidden)
        self.head = GroupedMLP(generators, self.m, [hidden] * head_layers + [out])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = apply_gate(x, self.gate)
        if self.m > 1:
            x = x.movedim(3, 2)  # (K, B, d_s, T, d_in)
        x = to_groups(x, self.m)  # (G, B, T, d_in)
        g, b = x.shape[:2]
        h = x.new_zeros(g, b, self.cell.hidden)
        c = x.new_zeros(g, b, self.cell.hidden)
        for t in range(x.shape[2]):
            h, c = self.cell(x[:, :, t], h, c)
        return from_groups(self.head(h), self.n_members, self.m)


class RICWM(WorldModel):
    """Recurrent ICWM over the history x_{t-τ}, ..., x_t (τ = ``ModelConfig.lag``).

    ``predict`` needs ``history=(past_states (n, τ, d_s), past_actions (n, τ, d_a))``, oldest first;
    ``predict_dataset`` rebuilds it from a :class:`Transitions`' episodes (edge-padded at episode starts).
    """

    kind = "ricwm"
    mask_policy = "optional"

    def _raw_inputs(self, states: np.ndarray, actions: np.ndarray,
                    history: tuple[np.ndarray, np.ndarray] | None) -> np.ndarray:
        lag, n = self.config.lag, states.shape[0]
        current = np.concatenate([states, actions], axis=-1)[:, None]
        if lag == 0:
            return current
        if history is None:
            raise DatasetError(f"history: R-ICWM with lag {lag} needs (past_states, past_actions)")
        past_s, past_a = (np.asarray(h, dtype=np.float64) for h in history)
        if past_s.shape != (n, lag, states.shape[1]) or past_a.shape != (n, lag, actions.shape[1]):
            raise DatasetError(f"history: expected shapes ({n}, {lag}, {states.shape[1]}) and "
                               f"({n}, {lag}, {actions.shape[1]}), got {past_s.shape} and {past_a.shape}")
        return np.concatenate([np.concatenate([past_s, past_a], axis=-1), current], axis=1)

    def history_for(self, data: Transitions) -> tuple[np.ndarray, np.ndarray] | None:
        return data.history(self.config.lag) if self.config.lag > 0 else None

    def _build_core(self, d_s: int, d_a: int, d_out: int, gate: torch.Tensor | None,
                    generators: list[torch.Generator]) -> nn.Module:
        return RecurrentCore(d_s + d_a, d_out, self.config.lstm_hidden, self.config.head_layers, gate, generators)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.core(x)

    def _loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        return self._sq(self.core(x), y, w).mean(dim=(1, 2))
