"""The dataset-quality table (paper, "Quality of the Collected datasets", Table demo_metrics).

Per dataset: reward = per-episode mean per-step reward (averaged over agents), reported as mean
+- std over episodes; episode length mean +- std; episode count. The paper's +- is over repeated
collections; ours is over the episodes of one collection (documented deviation).
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable

import numpy as np

from icwm_mj.collect.storage import Dataset


def quality_row(ds: Dataset) -> dict:
    """Summary of one dataset: env, obs mode, sigma, reward / length mean and std, episodes."""
    per_ep = np.array([np.mean(ds.episode(e)["rewards"]) for e in range(ds.n_episodes)])
    lengths = ds.lengths.astype(float)
    m = ds.manifest
    return {"env": m.get("env"), "kind": m.get("kind"), "obs": m.get("obs_mode"), "sigma": m.get("sigma"),
            "reward_mean": float(per_ep.mean()), "reward_std": float(per_ep.std()),
            "length_mean": float(lengths.mean()), "length_std": float(lengths.std()),
            "episodes": int(ds.n_episodes), "transitions": int(ds.n_transitions)}


def quality_table(datasets: Iterable[Dataset]) -> list[dict]:
    """One :func:`quality_row` per dataset, sorted by env, sigma (descending, as the paper), obs."""
    rows = [quality_row(ds) for ds in datasets]
    return sorted(rows, key=lambda r: (str(r["env"]), str(r["kind"]), -float(r["sigma"]), str(r["obs"])))


def to_csv(rows: list[dict]) -> str:
    if not rows:
        return ""
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return buf.getvalue()


def to_markdown(rows: list[dict]) -> str:
    """The paper's layout: one line per (env, kind, sigma), full and degraded side by side."""
    modes = sorted({r["obs"] for r in rows}, key=lambda o: (o != "full", o))
    groups: dict[tuple, dict[str, dict]] = {}
    for r in rows:
        groups.setdefault((r["env"], r["kind"], r["sigma"]), {})[r["obs"]] = r

    def cell(r: dict | None, key: str, fmt: str) -> str:
        return "-" if r is None else f"{r[key + '_mean']:{fmt}}±{r[key + '_std']:{fmt}}"

    head = ["env", "set", "σ"] + [f"reward ({m})" for m in modes] + [f"ep. length ({m})" for m in modes] \
        + [f"episodes ({m})" for m in modes]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for (env, kind, sigma), by in groups.items():
        vals = [env, kind, f"{sigma:.2f}"]
        vals += [cell(by.get(m), "reward", ".4f") for m in modes]
        vals += [cell(by.get(m), "length", ".1f") for m in modes]
        vals += [str(by[m]["episodes"]) if m in by else "-" for m in modes]
        lines.append("| " + " | ".join(vals) + " |")
    return "\n".join(lines) + "\n"
