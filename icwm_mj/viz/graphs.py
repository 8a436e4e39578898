"""Heatmaps of causal graphs (ground truth, discovered masks) over named variables."""

from __future__ import annotations

import io
import os
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from icwm_mj.io import atomic_write_bytes  # noqa: E402


def plot_adjacency(matrix: np.ndarray, inputs: Sequence[str], outputs: Sequence[str], *,
                   title: str = "", ax: plt.Axes | None = None, cmap: str = "Blues") -> plt.Axes:
    """Draw ``matrix`` (n_in, n_out) with inputs (time t) as rows and outputs (t+1) as columns."""
    m = np.asarray(matrix, float)
    if m.shape != (len(inputs), len(outputs)):
        raise ValueError(f"matrix shape {m.shape} does not match {len(inputs)} inputs x {len(outputs)} outputs")
    if ax is None:
        size = max(4.0, 0.18 * max(len(inputs), len(outputs)))
        _, ax = plt.subplots(figsize=(size * 1.1, size))
    ax.imshow(m, cmap=cmap, vmin=0.0, vmax=max(1.0, float(m.max()) if m.size else 1.0), aspect="auto",
              interpolation="nearest")
    fs = 7 if max(len(inputs), len(outputs)) < 40 else 5
    ax.set_yticks(range(len(inputs)), inputs, fontsize=fs)
    ax.set_xticks(range(len(outputs)), outputs, fontsize=fs, rotation=90)
    ax.set_ylabel("input at t")
    ax.set_xlabel("next state at t+1")
    if title:
        ax.set_title(title)
    return ax


def save_adjacency(path: str | os.PathLike, matrix: np.ndarray, inputs: Sequence[str],
                   outputs: Sequence[str], *, title: str = "") -> Path:
    """Write the heatmap PNG to ``path`` atomically."""
    ax = plot_adjacency(matrix, inputs, outputs, title=title)
    fig = ax.figure
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
