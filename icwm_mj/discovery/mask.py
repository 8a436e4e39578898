"""Statistical soft mask Γ (paper, appendix "Causal Structural Masking and AMLS").

    ψ_ij = log(α / (p_ij + ε)),     Γ_ij = σ(ψ_ij / κ) = 1 / (1 + exp(-ψ_ij / κ))

p_ij is the PCMCI+ p-value of the lagged link input i (at t) -> output j (at t+1); with κ = 1
this is Γ = α / (α + p + ε). Only the lagged skeleton is used: contemporaneous entries
(tau = 0) are dropped (paper, "Causal Structure Discovery"). The binary mask is ``p <= α``
(tigramite's "dependent" convention).

In the pipeline PCMCI+ runs on the per-step vector ``[state vars, action vars]`` with
``tau_max = 1``; the world-model mask for input i (at t) -> output j (at t+1) is
``p_matrix[i, j, 1]``, which :func:`lagged_mask` extracts by variable name.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.special import expit

__all__ = ["soft_mask", "LaggedMask", "lagged_mask", "graph_adjacency"]

DEFAULT_EPS = 1e-12


def soft_mask(p_values: np.ndarray, alpha: float, kappa: float = 1.0,
              eps: float = DEFAULT_EPS) -> np.ndarray:
    """Γ = sigmoid(log(α / (p + ε)) / κ), elementwise, same shape as ``p_values``."""
    if not 0.0 < alpha <= 1.0:
        raise ValueError(f"alpha: must lie in (0, 1], got {alpha}")
    if not kappa > 0.0:
        raise ValueError(f"kappa: must be > 0, got {kappa}")
    if not eps > 0.0:
        raise ValueError(f"eps: must be > 0, got {eps}")
    p = np.asarray(p_values, dtype=np.float64)
    if np.isnan(p).any() or (p < 0).any() or (p > 1).any():
        raise ValueError("p_values: must lie in [0, 1] without NaN")
    return expit((np.log(alpha) - np.log(p + eps)) / kappa)


@dataclass(frozen=True)
class LaggedMask:
    """World-model mask over named inputs (at t) and outputs (at t + lag).

    Attributes (arrays are read-only)
    ----------
    inputs, outputs : variable names, in row / column order.
    p_values : (n_inputs, n_outputs) PCMCI+ p-values.
    soft : (n_inputs, n_outputs) Γ.
    binary : (n_inputs, n_outputs) bool, ``p <= alpha``.
    alpha, kappa, eps, lag : the parameters used.
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    p_values: np.ndarray
    soft: np.ndarray
    binary: np.ndarray
    alpha: float
    kappa: float
    eps: float
    lag: int

    @classmethod
    def from_p_values(cls, inputs: Sequence[str], outputs: Sequence[str], p_values: np.ndarray, alpha: float,
                      kappa: float = 1.0, eps: float = DEFAULT_EPS, lag: int = 1) -> "LaggedMask":
        """The mask of p-values ``p_values`` (n_inputs, n_outputs): Γ by :func:`soft_mask`, binary
        ``p <= alpha``, every array read-only."""
        p = _frozen(np.asarray(p_values, dtype=np.float64))
        return cls(inputs=tuple(inputs), outputs=tuple(outputs), p_values=p,
                   soft=_frozen(soft_mask(p, alpha, kappa, eps)), binary=_frozen(p <= alpha),
                   alpha=float(alpha), kappa=float(kappa), eps=float(eps), lag=int(lag))

    @property
    def gate(self) -> np.ndarray:
        """(n_inputs,) input gate: the largest Γ over outputs (an input is kept if it drives
        any output)."""
        return self.soft.max(axis=1)

    @property
    def binary_gate(self) -> np.ndarray:
        """(n_inputs,) bool: the input is a significant parent of at least one output."""
        return self.binary.any(axis=1)

    def parents(self, output: str) -> list[str]:
        """Names of the inputs with a significant link into ``output``."""
        j = self.outputs.index(output)
        return [self.inputs[i] for i in np.nonzero(self.binary[:, j])[0]]


def _indices(names: Sequence[str], wanted: Sequence[str] | None, field: str) -> list[int]:
    if wanted is None:
        return list(range(len(names)))
    if isinstance(wanted, str):
        raise TypeError(f"{field}: expected a sequence of names, got a single str")
    pos = {n: k for k, n in enumerate(names)}
    unknown = [w for w in wanted if w not in pos]
    if unknown:
        raise KeyError(f"{field}: unknown variable names {unknown}")
    return [pos[w] for w in wanted]


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


def lagged_mask(result: dict, inputs: Sequence[str] | None = None,
                outputs: Sequence[str] | None = None, *, alpha: float | None = None,
                kappa: float = 1.0, eps: float = DEFAULT_EPS, lag: int = 1) -> LaggedMask:
    """Soft and binary world-model mask from a :func:`pcmciplus` result.

    ``Γ[a, b]`` gates input ``inputs[a]`` (at t) for output ``outputs[b]`` (at t + lag) and is
    computed from ``result['p_matrix'][i, j, lag]``. ``alpha`` defaults to the result's
    ``alpha_level``; inputs/outputs default to all variables in data order.
    """
    names = list(result["var_names"])
    p_matrix = np.asarray(result["p_matrix"])
    tau_max = p_matrix.shape[2] - 1
    if isinstance(lag, bool) or not isinstance(lag, (int, np.integer)) or not 1 <= lag <= tau_max:
        raise ValueError(f"lag: must be an int in [1, {tau_max}] (lag 0 is contemporaneous and "
                         f"not part of the lagged skeleton), got {lag!r}")
    a = float(result.get("alpha_level", 0.005) if alpha is None else alpha)
    rows = _indices(names, inputs, "inputs")
    cols = _indices(names, outputs, "outputs")
    p = p_matrix[np.ix_(rows, cols, [lag])][:, :, 0]
    return LaggedMask.from_p_values([names[i] for i in rows], [names[j] for j in cols], p, a, kappa, eps, lag)


def graph_adjacency(result: dict, inputs: Sequence[str] | None = None,
                    outputs: Sequence[str] | None = None, *, lag: int = 1) -> np.ndarray:
    """(n_inputs, n_outputs) bool: the PCMCI+ graph has ``input(t-lag) --> output(t)``."""
    names = list(result["var_names"])
    graph = np.asarray(result["graph"])
    if not 1 <= lag <= graph.shape[2] - 1:
        raise ValueError(f"lag: must lie in [1, {graph.shape[2] - 1}], got {lag}")
    rows = _indices(names, inputs, "inputs")
    cols = _indices(names, outputs, "outputs")
    return graph[np.ix_(rows, cols, [lag])][:, :, 0] == "-->"
