"""Causal gates: how a mask over x_t = (s_t, a_t) enters a world model.

Gate kinds:

* ``input`` (the paper's): one gate per input variable, ``x ⊙ γ`` with ``γ`` of shape ``(d_in,)``.
  A matrix mask ``Γ (d_in, d_s)`` is reduced over outputs with a max (an input stays open as much as
  its strongest outgoing edge), which is why this gate cannot express input×output sparsity.
* ``matrix`` (beyond the paper): output ``j`` is predicted by its own network from ``x ⊙ Γ[:, j]``.
  A vector mask is broadcast to every output.
* ``input_hard`` / ``matrix_hard``: the same, with Γ rounded to {0, 1} at 0.5 (Γ >= 0.5 exactly when
  p <= α). A soft value of 0.005 only rescales a standardized input, which the first dense layer can
  undo by growing that input's weights 200x; a hard zero cannot be undone. Kept beside the paper's.

Only the *physical* outputs are predicted (``outputs``; see :mod:`icwm_mj.models.derived`), so the
input gate's max and the matrix gate's columns run over those outputs.

Masks are numpy arrays of values in [0, 1] (a soft mask Γ = sigmoid(log(α/(p+ε))/κ) or a binary
graph); the discovery stage produces them, this module only validates and shapes them.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
import torch

from icwm_mj.models.errors import MaskError

GateKind = Literal["input", "matrix", "input_hard", "matrix_hard"]
GATE_KINDS: tuple[str, ...] = ("input", "matrix", "input_hard", "matrix_hard")


def align_mask(mask: object, input_names: tuple[str, ...], output_names: tuple[str, ...]) -> np.ndarray | None:
    """A mask as an array over the model's inputs (and outputs), in the model's column order.

    Arrays pass through unchanged. An object with ``inputs``, ``outputs`` and ``soft`` (a discovery
    ``LaggedMask``) is reordered by name; outputs it lacks get 0 (only derived outputs may be
    missing, and those are rebuilt, not predicted); an input it lacks is an error.
    """
    if mask is None or not all(hasattr(mask, a) for a in ("inputs", "outputs", "soft")):
        return mask
    rows = {n: k for k, n in enumerate(mask.inputs)}
    cols = {n: k for k, n in enumerate(mask.outputs)}
    missing = [n for n in input_names if n not in rows]
    if missing:
        raise MaskError(f"mask.inputs: lacks the model inputs {missing}")
    soft = np.asarray(mask.soft, dtype=np.float64)
    out = np.zeros((len(input_names), len(output_names)))
    for j, name in enumerate(output_names):
        if name in cols:
            out[:, j] = soft[[rows[n] for n in input_names], cols[name]]
    return out


def prepare_mask(mask: np.ndarray | None, d_in: int, d_s: int, gate: str,
                 require_binary: bool = False, outputs: np.ndarray | None = None) -> np.ndarray | None:
    """Validate ``mask`` and shape it for ``gate``.

    Args:
        mask: None (dense), ``(d_in,)`` input gate or ``(d_in, d_s)`` input×output matrix, values in [0, 1].
        d_in: number of inputs d_s + d_a.
        d_s: number of outputs (state variables).
        gate: ``"input"`` or ``"matrix"``.
        require_binary: reject values other than 0 and 1 (FOCUS, BC-WM use binary graphs).
        outputs: indices of the predicted outputs (None: all d_s); a matrix mask keeps only those columns.

    Returns:
        None, a float32 ``(d_in,)`` vector (input gates) or a float32 ``(d_in, len(outputs))`` matrix
        (matrix gates); hard gates hold only 0 and 1.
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
    cols = np.arange(d_s) if outputs is None else np.asarray(outputs, dtype=np.int64)
    if arr.ndim == 2:
        arr = arr[:, cols]
    if gate.startswith("input"):
        out = arr if arr.ndim == 1 else arr.max(axis=1)
    else:
        out = arr if arr.ndim == 2 else np.repeat(arr[:, None], len(cols), axis=1)
    if gate.endswith("_hard"):
        out = (out >= 0.5).astype(np.float64)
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
