"""The training curve of a MAPPO run (``reward.png`` in the run folder of ``icwm_mj.experts.train``), drawn
beside the trainer (matplotlib, Agg)."""

from __future__ import annotations

import io
from pathlib import Path

from icwm_mj.io import atomic_write_bytes


def plot_training(rows: list[dict], path: str | Path, title: str) -> Path:
    """Write the training curve PNG of a MAPPO run: episode return (training, stochastic; evaluation,
    pi_exp) and the evaluation success rate over frames, the BC warm start shaded. ``rows`` are
    the run's log rows (``log.csv``: ``frames``, ``phase``, ``train_return``, ``eval_return``,
    ``eval_success``; "" where a row has no value)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    f = [r["frames"] for r in rows if r["train_return"] != ""]
    ax[0].plot(f, [r["train_return"] for r in rows if r["train_return"] != ""], label="train (stochastic)")
    ev = [r for r in rows if r["eval_return"] != ""]
    ax[0].plot([r["frames"] for r in ev], [r["eval_return"] for r in ev], "o-", label="eval (pi_exp)")
    ax[0].set(xlabel="frames", ylabel="episode return (mean over agents)", title=title)
    ax[0].legend()
    ax[1].plot([r["frames"] for r in ev], [r["eval_success"] for r in ev], "o-")
    bc = [r["frames"] for r in rows if r.get("phase") == "bc"]
    if bc:
        for a in ax:
            a.axvspan(0, max(bc), color="0.9", zorder=0, label="BC warm start")
    ax[1].set(xlabel="frames", ylabel="eval success rate", ylim=(-0.02, 1.02), title="success (pi_exp)")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90)
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())
