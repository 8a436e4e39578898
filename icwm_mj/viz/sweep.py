"""Figures of a sweep, drawn only from its results table (:class:`icwm_mj.sweep.results.Results`).

* :func:`fig3_graph_error` — Figure 3A: graph error (normalized spectral distance) vs σ for PC and
  PCMCI+, one panel per observation mode (line style: sample regime; marker: agent count).
* :func:`fig3_adversarial` — Figure 3B: adversarial Δ_variance vs σ per model (median over datasets,
  band: min–max), one panel per (observation, regime); σ = 0-only models as flat references; the
  persistence and linear baselines of the same datasets beside them.
* :func:`fig3_error_vs_graph` — Figure 3D: adversarial Δ_variance vs graph error, one point per
  (model, σ) with the σ trajectory drawn as a line.
* :func:`fig3_common_cause` — Figure 3E: within-cell Spearman of graph error and adversarial error
  before (cells pool σ) and after (cells fix σ) conditioning on σ, per model.
* :func:`appendix_sweep` — the appendix sweeps: rows = evaluation set, columns = raw MSE, relative
  to σ = 0.5, variance-normalized; one figure per (observation, regime).

Each function writes ``NAME.png`` and ``NAME.pdf`` into a folder and returns the PNG paths.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from icwm_mj.evaluation.paper import PAPER  # noqa: E402
from icwm_mj.sweep.results import Results  # noqa: E402
from icwm_mj.sweep.stats import common_cause  # noqa: E402

MODEL_ORDER = ("awm", "icwm", "icwm_matrix", "ricwm", "ricwm_matrix", "cvae", "focus", "bcwm")
MODEL_LABEL = {"awm": "AWM", "icwm": "ICWM", "icwm_matrix": "ICWM (matrix gate)", "ricwm": "R-ICWM",
               "ricwm_matrix": "R-ICWM (matrix gate)", "cvae": "C-VAE", "focus": "FOCUS", "bcwm": "BC-WM"}
COLORS = {"awm": "#1f77b4", "icwm": "#d62728", "icwm_matrix": "#d62728", "ricwm": "#ff7f0e",
          "ricwm_matrix": "#ff7f0e", "cvae": "#7f7f7f", "focus": "#2ca02c", "bcwm": "#9467bd",
          "pcmciplus": "#d62728", "pc": "#1f77b4"}
STYLE = {"icwm_matrix": "--s", "ricwm_matrix": "--s", "awm": "-^", "cvae": "-D"}
"""Line and marker per model, so curves that coincide stay distinguishable (matrix gates dashed)."""
EVAL_LABEL = {"adversarial": "adversarial", "biased_optimal": "biased-optimal (σ=0.5)", "random": "random (σ=0.9)"}
METRIC_LABEL = {"mse": "raw MSE", "rel_sigma05": "relative to σ=0.5 (RSE)", "delta_variance": "MSE / Var",
                "persistence_ratio": "MSE / persistence MSE"}
REGIME_STYLE = {"normal": "-", "high": "--"}
AGENT_MARKER = {2: "o", 3: "s", 4: "^"}


def _paper_note(ax, text: str) -> None:
    """The paper's stated value for this panel, in a corner box (it states numbers, not curves)."""
    ax.text(0.02, 0.02, f"paper: {text}", transform=ax.transAxes, fontsize=6.5, va="bottom", ha="left",
            bbox={"boxstyle": "round", "fc": "#fff8dc", "ec": "#c8b560", "lw": 0.6})


def _save(fig, folder: Path, name: str) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    png = folder / f"{name}.png"
    fig.tight_layout()
    fig.savefig(png, dpi=130, bbox_inches="tight")
    fig.savefig(folder / f"{name}.pdf", bbox_inches="tight", metadata={"CreationDate": None})   # reproducible bytes
    plt.close(fig)
    return png


def _models(r: Results) -> list[str]:
    present = set(r.unique("model"))
    return [m for m in MODEL_ORDER if m in present]


def _member_rows(r: Results) -> Results:
    return r.mask(r["member"] >= 0)


def _obs_regimes(r: Results) -> list[tuple[str, str]]:
    return sorted({(o, g) for o, g in zip(r["obs"], r["regime"])})


def _positive(v: np.ndarray) -> bool:
    v = v[np.isfinite(v)]
    return v.size > 0 and bool(np.all(v > 0))


def fig3_graph_error(r: Results, folder: Path, metric: str = "normalized_spectral") -> Path | None:
    d = r.where(row_kind="discovery", metric=metric)
    if not len(d):
        return None
    obs_modes = d.unique("obs")
    fig, axes = plt.subplots(1, len(obs_modes), figsize=(4.2 * len(obs_modes), 3.4), squeeze=False, sharey=True)
    for ax, obs in zip(axes[0], obs_modes):
        for (alg, regime, agents), g in d.where(obs=obs).groups("mask", "regime", "agents"):
            sig = np.asarray(sorted(set(g["sigma"])))
            med = [np.median(g.where(sigma=s)["value"]) for s in sig]
            ax.plot(sig, med, REGIME_STYLE.get(regime, ":"), marker=AGENT_MARKER.get(int(agents), "o"),
                    color=COLORS.get(alg), label=f"{'PCMCI+' if alg == 'pcmciplus' else 'PC'} {regime} n={agents}")
        ax.set_title(f"{r['env'][0] if len(r) else ''} / {obs}")
        ax.set_xlabel("training σ")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("graph error (normalized spectral)")
    axes[0][-1].legend(fontsize=7)
    _paper_note(axes[0][0], f"falls with σ in every env; ρ(σ, graph error) = {PAPER['c3_rho']}")
    fig.suptitle("Fig. 3A: graph error vs σ")
    return _save(fig, folder, "fig3a_graph_error")


def _model_curves(ax, g: Results, metric_log: bool, baselines: bool = False) -> None:
    for m in _models(g):
        gm = g.where(model=m)
        sig = np.asarray(sorted(set(gm["sigma"])))
        vals = [gm.where(sigma=s)["value"] for s in sig]
        med = np.asarray([np.nanmedian(v) if np.isfinite(v).any() else np.nan for v in vals])
        lo = np.asarray([np.nanmin(v) if np.isfinite(v).any() else np.nan for v in vals])
        hi = np.asarray([np.nanmax(v) if np.isfinite(v).any() else np.nan for v in vals])
        if len(sig) == 1:        # σ = 0-only models: a flat reference across the sweep
            ax.axhline(med[0], color=COLORS[m], ls=":", lw=1.2, label=f"{MODEL_LABEL[m]} (σ=0)")
            continue
        ax.plot(sig, med, STYLE.get(m, "-o"), ms=3.5, mfc="none" if "matrix" in m else None, color=COLORS[m],
                label=MODEL_LABEL[m])
        ax.fill_between(sig, lo, hi, color=COLORS[m], alpha=0.12, lw=0)
    if baselines and len(g):     # persistence and the linear fit of the same datasets, on the same set
        sig = np.asarray(sorted(set(g["sigma"]) - {0.0}))
        for col, style, label in (("persistence", ":", "persistence (s' = s)"), ("linear", "-.", "linear fit")):
            med = [np.nanmedian(g.where(sigma=s)[col]) for s in sig]
            ax.plot(sig, med, style, color="k" if col == "persistence" else "#555555", lw=1.3, label=label)
    if metric_log:
        ax.set_yscale("log")
    ax.set_xlabel("training σ")
    ax.grid(alpha=0.3)


def fig3_adversarial(r: Results, folder: Path, metric: str = "delta_variance") -> Path | None:
    a = _member_rows(r.where(row_kind="model", eval_set="adversarial", metric=metric))
    if not len(a):
        return None
    groups = _obs_regimes(a)
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.4), squeeze=False)
    for ax, (obs, regime) in zip(axes[0], groups):
        g = a.where(obs=obs, regime=regime)
        _model_curves(ax, g, _positive(g["value"]), baselines=True)
        ax.set_title(f"{obs} / {regime}")
    axes[0][0].set_ylabel(f"adversarial {METRIC_LABEL.get(metric, metric)}")
    axes[0][-1].legend(fontsize=6)
    _paper_note(axes[0][0], f"falls monotonically with σ; ρ(σ, OOD error) = {PAPER['c4_rho']}")
    fig.suptitle("Fig. 3B: adversarial error vs σ (median over datasets, band: min–max; black: baselines)")
    return _save(fig, folder, "fig3b_adversarial")


def fig3_error_vs_graph(r: Results, folder: Path, metric: str = "delta_variance") -> Path | None:
    a = _member_rows(r.where(row_kind="model", eval_set="adversarial", metric=metric))
    a = a.mask(np.isfinite(a["graph_error"]))
    if not len(a):
        return None
    groups = _obs_regimes(a)
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 3.4), squeeze=False)
    for ax, (obs, regime) in zip(axes[0], groups):
        g = a.where(obs=obs, regime=regime)
        for m in _models(g):
            gm = g.where(model=m)
            sig = sorted(set(gm["sigma"]), reverse=True)          # σ = 0.99 -> 0.01
            xs = [np.median(gm.where(sigma=s)["graph_error"]) for s in sig]
            ys = [np.nanmedian(gm.where(sigma=s)["value"]) for s in sig]
            ax.scatter(gm["graph_error"], gm["value"], s=6, color=COLORS[m], alpha=0.35)
            ax.plot(xs, ys, ls="--", marker=STYLE.get(m, "-o").lstrip("-"), ms=4,
                    mfc="none" if "matrix" in m else None, color=COLORS[m], label=MODEL_LABEL[m])
        sig = sorted(set(g["sigma"]), reverse=True)   # the baselines of the same datasets and set
        xs = [np.median(g.where(sigma=s)["graph_error"]) for s in sig]
        for col, style, label in (("persistence", ":", "persistence (s' = s)"), ("linear", "-.", "linear fit")):
            ax.plot(xs, [np.nanmedian(g.where(sigma=s)[col]) for s in sig], style,
                    color="k" if col == "persistence" else "#555555", lw=1.3, label=label)
        if _positive(g["value"]):
            ax.set_yscale("log")
        ax.set_xlabel("graph error of the dataset's PCMCI+ graph")
        ax.set_title(f"{obs} / {regime}")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"adversarial {METRIC_LABEL.get(metric, metric)}")
    axes[0][-1].legend(fontsize=7)
    _paper_note(axes[0][0], f"pooled within-cell ρ = +{PAPER['fig3d_rho']}; σ slides points down-left")
    fig.suptitle("Fig. 3D: adversarial error vs graph error (line: σ trajectory)")
    return _save(fig, folder, "fig3d_error_vs_graph")


def common_cause_table(r: Results, metric: str = "delta_variance") -> list[dict]:
    """Claim C5's table (:func:`icwm_mj.sweep.stats.common_cause`) on the adversarial set: per model the
    within-cell Spearman(graph error, adversarial error) before and after conditioning on σ."""
    return common_cause(r, eval_set="adversarial", metric=metric)


def fig3_common_cause(r: Results, folder: Path, table: list[dict] | None = None) -> Path | None:
    table = common_cause_table(r) if table is None else table
    table = [t for t in table if t["model"] != "all"]
    if not table:
        return None
    fig, ax = plt.subplots(figsize=(1.2 * len(table) + 2.5, 3.4))
    x = np.arange(len(table))
    b = [t["before"].rho for t in table]
    a = [t["after"].rho for t in table]
    ax.bar(x - 0.18, np.nan_to_num(b), 0.36, label="cells pool σ (before)", color="#999999")
    ax.bar(x + 0.18, np.nan_to_num(a), 0.36, label="cells fix σ (after)", color="#d62728")
    for i, t in enumerate(table):
        for dx, s in ((-0.18, t["before"]), (0.18, t["after"])):
            if not np.isfinite(s.rho):
                ax.text(i + dx, 0.02, "n/a", ha="center", fontsize=7, rotation=90)
    ax.axhline(0, color="k", lw=0.8)
    ax.axhline(PAPER["c5_before"], color="#999999", ls="--", lw=1, label=f"paper, before: +{PAPER['c5_before']}")
    ax.axhline(PAPER["c5_after"], color="#d62728", ls="--", lw=1, label=f"paper, after: {PAPER['c5_after']}")
    for i, t in enumerate(table):
        if t["model"] == "awm":
            ax.plot(i - 0.18, PAPER["c5_awm"], "k*", ms=8, label=f"paper, AWM before: +{PAPER['c5_awm']}")
    ax.set_xticks(x, [MODEL_LABEL.get(t["model"], t["model"]) for t in table])
    ax.set_ylabel("within-cell Spearman ρ\n(graph error, adversarial error)")
    ax.set_ylim(-1, 1)
    ax.legend(fontsize=7)
    ax.set_title("Fig. 3E: common-cause check (AWM never sees the graph)")
    return _save(fig, folder, "fig3e_common_cause")


def appendix_sweep(r: Results, folder: Path,
                   metrics: tuple[str, ...] = ("mse", "rel_sigma05", "delta_variance")) -> list[Path]:
    m = _member_rows(r.where(row_kind="model"))
    out = []
    for obs, regime in _obs_regimes(m):
        g = m.where(obs=obs, regime=regime)
        sets = [s for s in ("adversarial", "biased_optimal", "random") if s in set(g["eval_set"])]
        fig, axes = plt.subplots(len(sets), len(metrics), figsize=(4.0 * len(metrics), 2.9 * len(sets)),
                                 squeeze=False)
        for i, es in enumerate(sets):
            for j, metric in enumerate(metrics):
                gg = g.where(eval_set=es, metric=metric)
                ax = axes[i][j]
                _model_curves(ax, gg, metric != "rel_sigma05" and _positive(gg["value"]))
                for bname, ls in (("persistence", "-."), ("linear", (0, (1, 1)))):
                    v = gg[bname]
                    if np.isfinite(v).any() and metric != "persistence_ratio":
                        sig = sorted(set(gg["sigma"]))
                        ax.plot(sig, [np.nanmedian(gg.where(sigma=s)[bname]) for s in sig], color="k", ls=ls,
                                lw=0.9, label=bname)
                if i == 0:
                    ax.set_title(METRIC_LABEL.get(metric, metric))
                if j == 0:
                    ax.set_ylabel(EVAL_LABEL.get(es, es))
        axes[0][-1].legend(fontsize=6)
        env = g["env"][0] if len(g) else ""
        fig.suptitle(f"World-model error sweep: {env} / {obs} / {regime} (median over seeds, band: min–max)")
        out.append(_save(fig, folder, f"sweep_{obs}_{regime}"))
    return out


def all_figures(results_path: str | Path, folder: str | Path) -> dict[str, list[Path]]:
    """Every figure of the sweep from ``results.parquet``; returns {name: [png paths]}."""
    r = Results.read(results_path)
    folder = Path(folder)
    out: dict[str, list[Path]] = {}
    for name, fn in (("fig3a", fig3_graph_error), ("fig3b", fig3_adversarial), ("fig3d", fig3_error_vs_graph),
                     ("fig3e", fig3_common_cause)):
        p = fn(r, folder)
        out[name] = [p] if p else []
    out["appendix"] = appendix_sweep(r, folder)
    return out
