"""C-VAE^inj: a VAE whose latent transition is constrained by the causal mask (paper Appendix).

    z_t ~ q(z | v_t) = N(μ(h), Σ(h)),  h = MLP^(3)(v_t)                       (encoder)
    z_{t+1} = ReLU(W_z (z_t ⊙ C) + W_a a_t + b_z) + ε,  ε ~ N(0, σ_ε² I)      (causal transition)
    ŝ_{t+1} = MLP^(3)(z_{t+1})                                                (decoder)

z_t has one coordinate per state variable (d_z = d_s) and z_{t+1} one per predicted (physical)
output, so the mask's state block can be injected: with the input gate ``z ⊙ γ_s`` (γ_s = the
mask's state entries, paper), with the matrix gate the weights are masked, ``W_z ⊙ Γ_ss`` and
``W_a ⊙ Γ_as``. The loss is the negative ELBO
``Σ_d (Δ̂ - Δ)² + β KL(q || N(0, I))`` on the standardized residual targets (the validation score is
the same loss on the deterministic path). ``predict`` is the deterministic
path (z = μ, ε = 0); :meth:`CVAE.sample` draws from the latent posterior for uncertainty summaries.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from icwm_mj.models.base import _PREDICT_CHUNK, WorldModel
from icwm_mj.models.ensemble import GroupedLinear, GroupedMLP
from icwm_mj.models.gates import is_matrix


class CVAECore(nn.Module):
    """K causal VAEs: ``(K, B, d_s + d_a)`` standardized inputs -> ``(K, B, d_out)`` and KL ``(K, B)``."""

    def __init__(self, d_s: int, d_a: int, d_out: int, hidden: int, n_layers: int, gate: torch.Tensor | None,
                 noise: float, generators: list[torch.Generator]) -> None:
        super().__init__()
        self.d_s, self.noise = d_s, noise
        matrix = is_matrix(gate)
        self.register_buffer("latent_gate", gate[:d_s] if gate is not None and not matrix else None)
        self.encoder = GroupedMLP(generators, 1, [d_s + d_a] + [hidden] * n_layers + [2 * d_s])
        self.w_z = GroupedLinear(generators, 1, d_s, d_out, weight_mask=gate[:d_s] if matrix else None)
        self.w_a = GroupedLinear(generators, 1, d_a, d_out, bias=False, weight_mask=gate[d_s:] if matrix else None)
        self.decoder = GroupedMLP(generators, 1, [d_out] + [hidden] * n_layers + [d_out])

    def forward(self, x: torch.Tensor, generator: torch.Generator | None) -> tuple[torch.Tensor, torch.Tensor]:
        """Sample the posterior and ε when ``generator`` is given, else the mean path (z = μ, ε = 0)."""
        mu, logvar = self.encoder(x).chunk(2, dim=-1)
        logvar = logvar.clamp(-10.0, 10.0)
        z = mu
        if generator is not None:
            z = mu + torch.exp(0.5 * logvar) * torch.randn(mu.shape, generator=generator, device=mu.device)
        if self.latent_gate is not None:
            z = z * self.latent_gate
        z_next = torch.relu(self.w_z(z) + self.w_a(x[..., self.d_s:]))
        if generator is not None and self.noise > 0:
            z_next = z_next + self.noise * torch.randn(z_next.shape, generator=generator, device=z_next.device)
        kl = 0.5 * (torch.exp(logvar) + mu ** 2 - 1.0 - logvar).sum(dim=-1)
        return self.decoder(z_next), kl


class CVAE(WorldModel):
    """Injected causal VAE (``C-VAE^inj``); paper default 100 epochs."""

    kind = "cvae"
    mask_policy = "optional"
    default_epochs = 100

    def _build_core(self, d_s: int, d_a: int, d_out: int, gate: torch.Tensor | None,
                    generators: list[torch.Generator]) -> nn.Module:
        return CVAECore(d_s, d_a, d_out, self.config.hidden, self.config.n_hidden_layers, gate,
                        self.config.transition_noise, generators)

    def _forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.core(x, None)[0]

    def _loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        pred, kl = self.core(x, self._noise)
        return (self._sq(pred, y, w).sum(dim=-1) + self.config.kl_weight * kl).mean(dim=1)

    def _val_loss(self, x: torch.Tensor, y: torch.Tensor, w: torch.Tensor | None = None) -> torch.Tensor:
        pred, kl = self.core(x, None)
        return (self._sq(pred, y, w).sum(dim=-1) + self.config.kl_weight * kl).sum(dim=1)

    def sample(self, states: np.ndarray, actions: np.ndarray,
               history: tuple[np.ndarray, np.ndarray] | None = None, n_draws: int = 1000,
               seed: int = 0) -> np.ndarray:
        """Posterior predictive draws ``(n_draws, n, d_s)`` in physical units.

        Each draw samples z ~ q(z | x) and ε; draw i comes from ensemble member ``i % K``.
        """
        states, actions = self._check_arrays(states, actions)
        x = self._standardize_x(self._raw_inputs(states, actions, history))
        gen = torch.Generator(device=self.device).manual_seed(seed)
        k, n = self.n_members, x.shape[0]
        member = torch.arange(n_draws, device=self.device) % k
        draw = torch.arange(n_draws, device=self.device)
        chunk = max(1, _PREDICT_CHUNK // n_draws)
        out = []
        with torch.no_grad():
            for i in range(0, n, chunk):
                xb = x[i:i + chunk]
                rep = xb.unsqueeze(0).expand(n_draws, *xb.shape).reshape(-1, xb.shape[-1])
                pred, _ = self.core(rep.unsqueeze(0).expand(k, *rep.shape), gen)
                out.append(pred.reshape(k, n_draws, xb.shape[0], -1)[member, draw])
        return self._decode(torch.cat(out, dim=1), states)
