"""Causal discovery: PCMCI+ and PC-stable in numpy (matched against tigramite 5.2), the
statistical soft mask Γ, and graph metrics.

Typical pipeline use (state vars s_t plus actions a_t, tau_max = 1)::

    res = pcmciplus(episodes, tau_max=1, pc_alpha=0.1, alpha_level=0.005,
                    ci_test="robust_parcorr", var_names=state_names + action_names)
    mask = lagged_mask(res, inputs=state_names + action_names, outputs=state_names, kappa=1.0)
    mask.soft      # (n_inputs, n_outputs) Γ for input(t) -> output(t+1) = p_matrix[i, j, 1]
    mask.gate      # (n_inputs,) max over outputs
    graph_metrics(mask, true_adjacency)   # SHD, L1, Frobenius, spectral, AUROC, AP
"""

from .ci_tests import CI_TESTS
from .data import ConstantColumnError, DiscoveryInputError, InsufficientSamplesError
from .mask import LaggedMask, graph_adjacency, lagged_mask, soft_mask
from .metrics import (
    auroc,
    average_precision,
    frobenius,
    graph_metrics,
    l1_shd,
    normalized_spectral_distance,
    shd,
    spectral_distance,
    square_adjacency,
)
from .pc import pc_stable
from .pcmci import lagged_pc, pcmciplus

__all__ = [
    "pcmciplus", "lagged_pc", "pc_stable", "CI_TESTS",
    "soft_mask", "lagged_mask", "LaggedMask", "graph_adjacency",
    "shd", "l1_shd", "frobenius", "spectral_distance", "normalized_spectral_distance",
    "auroc", "average_precision", "square_adjacency", "graph_metrics",
    "DiscoveryInputError", "ConstantColumnError", "InsufficientSamplesError",
]
