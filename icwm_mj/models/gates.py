"""Causal gates: how a mask over x_t = (s_t, a_t) enters a world model.

Two gate kinds:

* ``input`` (the paper's): one gate per input variable, ``x ⊙ γ`` with ``γ`` of shape ``(d_in,)``.
  A matrix mask ``Γ (d_in, d_s)`` is reduced over outputs with a max (an input stays open as much as
  its strongest outgoing edge), which is why this gate cannot express input×output sparsity.
* ``matrix`` (beyond the paper): output ``j`` is predicted by its own network from ``x ⊙ Γ[:, j]``.
  A vector mask is broadcast to every output.

Masks are numpy arrays of values in [0, 1] (a soft mask Γ = sigmoid(log(α/(p+ε))/κ) or a binary
graph); the discovery stage produces them, this module only validates and shapes them.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from icwm_mj.models.errors import MaskError

GateKind = Literal["input", "matrix"]
GATE_KINDS: tuple[str, ...] = ("input", "matrix")


def prepare_mask(mask: np.ndarray | None, d_in: int, d_s: int, gate: str,
                 require_binary: bool = False) -> np.ndarray | None:
    """Validate ``mask`` and shape it for ``gate``.

    Args:
        mask: None (dense), ``(d_in,)`` input gate or ``(d_in, d_s)`` input×output matrix, values in [0, 1].
        d_in: number of inputs d_s + d_a.
        d_s: number of outputs (state variables).
        gate: ``"input"`` or ``"matrix"``.
        require_binary: reject values other than 0 and 1 (FOCUS, BC-WM use binary graphs).

    Returns:
        None, a float32 ``(d_in,)`` vector (input gate) or a float32 ``(d_in, d_s)`` matrix (matrix gate).
    """
    if gate not in GATE_KINDS:
        raise MaskError(f"gate: must be one of {GATE_KINDS}, got {gate!r}")
    if mask is None:
        return None
    arr = np.asarray(mask)
    if not np.issubdtype(arr.dtype, np.number) and arr.dtype != np.bool_:
        raise MaskError(f"mask: expected a numeric array, got dtype {arr.dtype}")
    arr = arr.astype(np.float64)
    if arr.shape not in ((d_in,), (d_in, d_s)):
        raise MaskError(f"mask: expected shape ({d_in},) or ({d_in}, {d_s}), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or arr.min() < 0.0 or arr.max() > 1.0:
        raise MaskError("mask: values must be finite and in [0, 1]")
    if require_binary and not np.all((arr == 0.0) | (arr == 1.0)):
        raise MaskError("mask: this model needs a binary mask (values 0 or 1)")
    if gate == "input":
        out = arr if arr.ndim == 1 else arr.max(axis=1)
    else:
        out = arr if arr.ndim == 2 else np.repeat(arr[:, None], d_s, axis=1)
    return out.astype(np.float32)


def is_matrix(gate: torch.Tensor | None) -> bool:
    """Whether ``gate`` is an input x output matrix (each output sees only its own parents)."""
    return gate is not None and gate.ndim == 2


def output_groups(gate: torch.Tensor | None, d_s: int) -> tuple[int, int]:
    """(networks per member, outputs per network): a matrix gate gives each of the d_s state
    variables its own single-output network, any other gate one network for all d_s."""
    return (d_s, 1) if is_matrix(gate) else (1, d_s)


def apply_gate(x: torch.Tensor, gate: torch.Tensor | None) -> torch.Tensor:
    """Gate standardized inputs.

    Args:
        x: ``(..., d_in)`` standardized inputs (a closed gate sends an input to its training mean).
        gate: None, ``(d_in,)`` or ``(d_in, d_s)``.

    Returns:
        ``(..., d_in)`` for None / a vector, ``(..., d_s, d_in)`` (one copy per output) for a matrix.
    """
    if gate is None:
        return x
    if gate.ndim == 1:
        return x * gate
    return x.unsqueeze(-2) * gate.T
