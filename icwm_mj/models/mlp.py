"""The MLP world models: AWM, FOCUS, BC-WM and ICWM (paper Appendix "Baseline Architectures").

All four are ŝ_{t+1} = s_t + MLP_3(x_t ⊙ C) (the residual form, :mod:`icwm_mj.models.base`) with 3
hidden layers of 32 units per agent; they differ only
in the mask they accept (the data they are trained on is the caller's choice: the paper trains FOCUS
and BC-WM on σ = 0 data):

* AWM: no mask (dense).
* FOCUS: binary mask from the PC algorithm.
* BC-WM: binary mask from PCMCI+.
* ICWM: soft mask Γ = sigmoid(log(α/(p+ε))/κ) from PCMCI+ p-values.

With ``gate="matrix"`` the model is d_s per-output MLPs (output j sees x ⊙ Γ[:, j]), all evaluated
in one grouped matmul.
"""

from __future__ import annotations

import torch
from torch import nn

from icwm_mj.models.base import WorldModel
from icwm_mj.models.ensemble import GroupedMLP, from_groups
from icwm_mj.models.gates import apply_gate, is_matrix, output_groups


class MLPCore(nn.Module):
    """K gated MLPs: ``(K, B, d_in)`` standardized inputs -> ``(K, B, d_s)``."""

    def __init__(self, d_in: int, d_s: int, hidden: int, n_layers: int, gate: torch.Tensor | None,
                 generators: list[torch.Generator]) -> None:
        super().__init__()
        self.n_members = len(generators)
        self.m, out = output_groups(gate, d_s)
        self.register_buffer("gate", gate)
        self.mlp = GroupedMLP(generators, self.m, [d_in] + [hidden] * n_layers + [out])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if self.m > 1:                      # matrix gate: folded into the first layer (GroupedMLP.forward)
            return from_groups(self.mlp(x, gate=self.gate), self.n_members, self.m)
        return self.mlp(apply_gate(x, self.gate))


class _MLPWorldModel(WorldModel):
    def _build_core(self, d_s: int, d_a: int, d_out: int, gate: torch.Tensor | None,
                    generators: list[torch.Generator]) -> nn.Module:
        hidden = self.config.output_hidden if is_matrix(gate) else self.config.hidden
        return MLPCore(d_s + d_a, d_out, hidden, self.config.n_hidden_layers, gate, generators)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.core(x)

    def _loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        return self._sq(self.core(x), y, w).mean(dim=(1, 2))


class AWM(_MLPWorldModel):
    """Associative world model: dense MLP_3([s_t, a_t]); takes no mask."""

    kind = "awm"
    mask_policy = "none"


class FOCUS(_MLPWorldModel):
    """FOCUS baseline: MLP_3([s_t, a_t] ⊙ C) with a binary PC-algorithm mask C."""

    kind = "focus"
    mask_policy = "binary"


class BCWM(_MLPWorldModel):
    """Behavioral-cloning world model: MLP_3(v_t ⊙ C) with a binary PCMCI+ mask C."""

    kind = "bcwm"
    mask_policy = "binary"


class ICWM(_MLPWorldModel):
    """Implicit causal world model: MLP_3(v_t ⊙ Γ) with the soft PCMCI+ mask Γ."""

    kind = "icwm"
    mask_policy = "required"
