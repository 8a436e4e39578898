"""Graph metrics between a discovered graph / mask and a ground-truth adjacency
(paper, "Evaluation Metrics" and "Causal Metric Stress Tests").

All metrics take two arrays of the same shape; a matrix entry [i, j] means "i (at t) drives
j (at t+1)". Conventions:

* **binary SHD**: the number of entries whose presence differs (after thresholding soft
  inputs at ``threshold``). A reversed edge i->j versus j->i therefore counts 2 (one missing,
  one extra) by default; ``reversed_as_one=True`` counts it once (square matrices only). For
  the lagged world-model graph (inputs at t, outputs at t+1) a "reversal" is a different link,
  so the default is the natural one.
* **L1 SHD** (continuous SHD): ``sum |pred - true|``.
* **Frobenius**: ``||pred - true||_F``.
* **spectral distance**: L2 distance between the eigenvalue vectors of the two (square)
  matrices, each sorted by descending real part, then descending imaginary part; complex
  differences enter by modulus. A rectangular (inputs x outputs) matrix is first embedded in a
  square adjacency over the union of the names (:func:`square_adjacency`).
* **normalized spectral distance**: spectral distance / (||λ(pred)|| + ||λ(true)||), in
  [0, 1] by the triangle inequality (0 when both spectra vanish). The paper names no
  normalisation; this one is ours.
* **AUROC / average precision**: threshold-free ranking quality of the soft scores against
  the true edges (scikit-learn); NaN when the truth has only one class.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from .mask import LaggedMask

__all__ = [
    "shd", "l1_shd", "frobenius", "spectral_distance", "normalized_spectral_distance",
    "auroc", "average_precision", "square_adjacency", "graph_metrics",
]


def _pair(pred, true) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(pred, dtype=np.float64)
    t = np.asarray(true, dtype=np.float64)
    if p.shape != t.shape:
        raise ValueError(f"pred has shape {p.shape}, true has shape {t.shape}")
    if p.ndim != 2:
        raise ValueError(f"expected 2-D adjacency matrices, got shape {p.shape}")
    if np.isnan(p).any() or np.isnan(t).any():
        raise ValueError("adjacency matrices must not contain NaN")
    return p, t


def shd(pred: np.ndarray, true: np.ndarray, *, threshold: float = 0.5,
        reversed_as_one: bool = False) -> int:
    """Binary structural Hamming distance (entries compared after ``> threshold``)."""
    p, t = _pair(pred, true)
    pb, tb = p > threshold, t > threshold
    diff = int(np.sum(pb != tb))
    if reversed_as_one:
        if pb.shape[0] != pb.shape[1]:
            raise ValueError("reversed_as_one needs square matrices over one node set")
        rev = pb & ~tb & ~pb.T & tb.T  # pred has only i->j where the truth has only j->i
        diff -= int(rev.sum())
    return diff


def l1_shd(pred: np.ndarray, true: np.ndarray) -> float:
    """Continuous SHD: sum of absolute entry differences."""
    p, t = _pair(pred, true)
    return float(np.abs(p - t).sum())


def frobenius(pred: np.ndarray, true: np.ndarray) -> float:
    """Frobenius norm of the difference."""
    p, t = _pair(pred, true)
    return float(np.linalg.norm(p - t))


def _spectrum(a: np.ndarray) -> np.ndarray:
    if a.shape[0] != a.shape[1]:
        raise ValueError(f"spectral distance needs square matrices, got {a.shape}; embed "
                         "inputs x outputs matrices with square_adjacency")
    ev = np.linalg.eigvals(a)
    return ev[np.lexsort((-ev.imag, -ev.real))]


def spectral_distance(pred: np.ndarray, true: np.ndarray) -> float:
    """L2 distance between the sorted eigenvalues of two square matrices."""
    p, t = _pair(pred, true)
    return float(np.sqrt(np.sum(np.abs(_spectrum(p) - _spectrum(t)) ** 2)))


def normalized_spectral_distance(pred: np.ndarray, true: np.ndarray) -> float:
    """Spectral distance divided by ||λ(pred)|| + ||λ(true)|| (0 if both are 0)."""
    p, t = _pair(pred, true)
    lp, lt = _spectrum(p), _spectrum(t)
    scale = float(np.linalg.norm(lp) + np.linalg.norm(lt))
    if scale == 0.0:
        return 0.0
    return float(np.sqrt(np.sum(np.abs(lp - lt) ** 2)) / scale)


def auroc(scores: np.ndarray, true: np.ndarray) -> float:
    """Area under the ROC curve of ``scores`` for the true edges (NaN if one class)."""
    s, t = _pair(scores, true)
    y = t.ravel() > 0.5
    if y.all() or not y.any():
        return float("nan")
    from sklearn.metrics import roc_auc_score  # heavy import, only when needed

    return float(roc_auc_score(y, s.ravel()))


def average_precision(scores: np.ndarray, true: np.ndarray) -> float:
    """Average precision of ``scores`` for the true edges (NaN if one class)."""
    s, t = _pair(scores, true)
    y = t.ravel() > 0.5
    if y.all() or not y.any():
        return float("nan")
    from sklearn.metrics import average_precision_score

    return float(average_precision_score(y, s.ravel()))


def square_adjacency(matrix: np.ndarray, inputs: Sequence[str],
                     outputs: Sequence[str]) -> tuple[np.ndarray, list[str]]:
    """Embed an (inputs x outputs) matrix in a square adjacency over the union of names.

    Nodes are ``inputs`` followed by outputs that are not inputs; ``A[node(i), node(o)] =
    matrix[i, o]``. Returns ``(A, node_names)``.
    """
    m = np.asarray(matrix, dtype=np.float64)
    if m.shape != (len(inputs), len(outputs)):
        raise ValueError(f"matrix has shape {m.shape}, names give "
                         f"({len(inputs)}, {len(outputs)})")
    nodes = list(inputs) + [o for o in outputs if o not in set(inputs)]
    pos = {n: k for k, n in enumerate(nodes)}
    a = np.zeros((len(nodes), len(nodes)))
    a[np.ix_([pos[i] for i in inputs], [pos[o] for o in outputs])] = m
    return a, nodes


def _align(truth, truth_inputs, truth_outputs, inputs, outputs) -> np.ndarray:
    t = np.asarray(truth)
    if t.dtype != bool:
        if not np.isin(t, (0, 1)).all():
            raise ValueError("truth: expected a boolean (or 0/1) adjacency")
        t = t.astype(bool)
    if truth_inputs is None and truth_outputs is None:
        if t.shape != (len(inputs), len(outputs)):
            raise ValueError(f"truth has shape {t.shape}, the mask is "
                             f"({len(inputs)}, {len(outputs)}); pass truth_inputs/outputs")
        return t
    ti = list(inputs if truth_inputs is None else truth_inputs)
    to = list(outputs if truth_outputs is None else truth_outputs)
    if t.shape != (len(ti), len(to)):
        raise ValueError(f"truth has shape {t.shape}, truth names give ({len(ti)}, {len(to)})")
    missing = [n for n in inputs if n not in ti] + [n for n in outputs if n not in to]
    if missing:
        raise KeyError(f"truth: no entry for variables {missing}")
    return t[np.ix_([ti.index(n) for n in inputs], [to.index(n) for n in outputs])]


def graph_metrics(pred: LaggedMask | np.ndarray, truth: np.ndarray, *,
                  inputs: Sequence[str] | None = None, outputs: Sequence[str] | None = None,
                  truth_inputs: Sequence[str] | None = None,
                  truth_outputs: Sequence[str] | None = None) -> dict[str, float]:
    """All metrics of a discovered mask against a boolean truth of shape (inputs, outputs).

    ``pred`` is a :class:`LaggedMask` (its soft and binary matrices are scored) or a plain
    (n_inputs, n_outputs) array in [0, 1] (binary = ``> 0.5``). Truth rows/columns are
    matched by name when ``truth_inputs`` / ``truth_outputs`` are given. Spectral metrics use
    :func:`square_adjacency`. Keys: ``shd``, ``l1_shd``, ``frobenius``, ``frobenius_binary``,
    ``spectral``, ``spectral_binary``, ``normalized_spectral``, ``normalized_spectral_binary``,
    ``auroc``, ``average_precision``.
    """
    if isinstance(pred, LaggedMask):
        soft, binary = pred.soft, pred.binary
        inputs, outputs = list(pred.inputs), list(pred.outputs)
    else:
        soft = np.asarray(pred, dtype=np.float64)
        if soft.ndim != 2:
            raise ValueError(f"pred: expected an (inputs, outputs) matrix, got {soft.shape}")
        binary = soft > 0.5
        inputs = [f"in{k}" for k in range(soft.shape[0])] if inputs is None else list(inputs)
        outputs = [f"out{k}" for k in range(soft.shape[1])] if outputs is None else list(outputs)
    t = _align(truth, truth_inputs, truth_outputs, inputs, outputs).astype(np.float64)
    b = binary.astype(np.float64)
    sq = {name: square_adjacency(m, inputs, outputs)[0]
          for name, m in (("soft", soft), ("binary", b), ("truth", t))}
    return {
        "shd": float(shd(b, t)),
        "l1_shd": l1_shd(soft, t),
        "frobenius": frobenius(soft, t),
        "frobenius_binary": frobenius(b, t),
        "spectral": spectral_distance(sq["soft"], sq["truth"]),
        "spectral_binary": spectral_distance(sq["binary"], sq["truth"]),
        "normalized_spectral": normalized_spectral_distance(sq["soft"], sq["truth"]),
        "normalized_spectral_binary": normalized_spectral_distance(sq["binary"], sq["truth"]),
        "auroc": auroc(soft, t),
        "average_precision": average_precision(soft, t),
    }
