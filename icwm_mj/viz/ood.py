"""Figures of the out-of-distribution analyses (matplotlib, Agg), drawn over the scene geometry
where the quantity is spatial.

* :func:`error_density_figure`: per-cell error maps over the layout (walls, doors, goals), rows
  (model, σ) x columns (observation, regime), one shared log colour scale; the pinned agents as
  magenta squares, the a-priori interaction zone dashed cyan, BH-flagged cells with a gold dot.
* :func:`delta_figure`: the shifted-minus-source surface Δ(x, y) over each shifted layout (shared
  symmetric-log diverging scale), cells with no source counterpart hatched and coloured by their raw
  error.
* :func:`regions_figure`: give_way's three regions on the geometry above the per-region median
  |Δ| of every model and layout.
* :func:`velocity_split_figure`, :func:`ablation_figure`, :func:`structure_figure`,
  :func:`uncertainty_figure`: the summary plots; :func:`cloud_scene_figure`: spine-and-cloud draws
  of the agents' next positions over the scene for an in- and an out-of-distribution transition.

Each function takes plain arrays / dicts and writes a PNG atomically, returning its path.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import LogNorm, SymLogNorm  # noqa: E402
from matplotlib.patches import Circle, Rectangle  # noqa: E402

from icwm_mj.io import atomic_write_bytes  # noqa: E402
from icwm_mj.scenes.layout import Layout  # noqa: E402
from icwm_mj.viz.layout import plot_layout  # noqa: E402

PIN_COLOR = (0.85, 0.1, 0.75)
ZONE_COLOR = (0.0, 0.8, 0.9)
FLAG_COLOR = (1.0, 0.78, 0.1)
REGION_COLORS = {"wall": (0.55, 0.55, 0.58), "connector": (0.95, 0.75, 0.1), "notch": (0.85, 0.2, 0.2)}
MODEL_COLORS = {"icwm": "tab:blue", "ricwm": "tab:green", "awm": "tab:orange", "cvae": "tab:purple",
                "focus": "tab:brown", "bcwm": "tab:gray", "persistence": "k", "linear": "tab:olive"}


def _save(fig: plt.Figure, path: str | os.PathLike, dpi: int = 110) -> Path:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return atomic_write_bytes(path, buf.getvalue())


def _save_map_grid(fig: plt.Figure, axes, sm, label: str, title: str, path: str | os.PathLike) -> Path:
    """Finish a rows x cols grid of scene maps: spacing, one shared colour bar (when a panel drew), title, save."""
    fig.subplots_adjust(hspace=0.55, wspace=0.15)
    if sm is not None:
        fig.colorbar(sm, ax=axes, shrink=0.8, label=label)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def _panel_size(layout: Layout, width: float = 6.0) -> tuple[float, float]:
    (x0, y0), (x1, y1) = layout.bounds.lo, layout.bounds.hi
    return width, max(1.1, width * (y1 - y0) / (x1 - x0) + 0.45)


def _bare(ax: plt.Axes, layout: Layout, title: str) -> None:
    """The layout's walls, doors and goals without spawn boxes, room fill faded (cells cover it)."""
    plot_layout(layout, ax=ax, title=title)
    for p in list(ax.patches):
        if p.get_zorder() == 0:
            p.set_alpha(0.25)
        elif p.get_zorder() == 5:       # spawn regions
            p.remove()
    for t in list(ax.texts):
        t.remove()
    ax.title.set_fontsize(8)
    ax.set_xlabel("")
    ax.set_ylabel("")
    ax.tick_params(labelsize=6)


def draw_cells(ax: plt.Axes, centres: np.ndarray, values: np.ndarray, resolution: float, cmap, norm,
               flagged: np.ndarray | None = None, hatch: np.ndarray | None = None, zorder: float = 1.5):
    """Squares of side ``resolution`` at ``centres`` coloured by ``values``; flagged cells get a gold
    dot, ``hatch`` cells a hatch. Returns a ScalarMappable for a colorbar."""
    cm = plt.get_cmap(cmap)
    for k, (c, v) in enumerate(zip(np.asarray(centres), np.asarray(values))):
        if not np.isfinite(v):
            continue
        ax.add_patch(Rectangle((c[0] - resolution / 2, c[1] - resolution / 2), resolution, resolution,
                               facecolor=cm(norm(v)), edgecolor="none", zorder=zorder,
                               hatch="xxx" if hatch is not None and hatch[k] else None))
    if flagged is not None and np.any(flagged):
        # a gold dot per flagged cell (a border would hide the colour of cells this small)
        f = np.asarray(centres)[np.asarray(flagged, bool)]
        ax.scatter(f[:, 0], f[:, 1], s=1.5, color=FLAG_COLOR, marker="s", linewidths=0, zorder=zorder + 1)
    sm = plt.cm.ScalarMappable(norm=norm, cmap=cm)
    sm.set_array([])
    return sm


def draw_zone(ax: plt.Axes, layout: Layout, zone_centres: np.ndarray, resolution: float,
              pins: Sequence[np.ndarray] = (), lidar_range: float | None = None) -> None:
    """The a-priori interaction zone, dashed cyan: navigation's lidar disc around each pin, else the
    bounding box of the zone's cells."""
    if layout.env == "navigation" and lidar_range:
        for p in pins:
            ax.add_patch(Circle(tuple(p), lidar_range, fill=False, edgecolor=ZONE_COLOR, linestyle="--",
                                linewidth=1.2, zorder=6))
        return
    z = np.asarray(zone_centres).reshape(-1, 2)
    if len(z) == 0:
        return
    lo, hi = z.min(axis=0) - resolution / 2, z.max(axis=0) + resolution / 2
    ax.add_patch(Rectangle(tuple(lo), *(hi - lo), fill=False, edgecolor=ZONE_COLOR, linestyle="--",
                           linewidth=1.3, zorder=6))


def draw_pins(ax: plt.Axes, pins: Sequence[np.ndarray], radius: float) -> None:
    for p in pins:
        ax.add_patch(Rectangle((p[0] - radius, p[1] - radius), 2 * radius, 2 * radius, facecolor="none",
                               edgecolor=PIN_COLOR, linewidth=1.6, zorder=7))


def density_scale(panels: Mapping[tuple[str, str], Mapping]) -> tuple[float, float]:
    """The log colour range of error maps (1% quantile to max of every panel's positive values), so
    pages drawn from subsets of ``panels`` share one scale."""
    vals = np.concatenate([np.asarray(p["values"], float) for p in panels.values()]) if panels else np.ones(1)
    vals = vals[np.isfinite(vals) & (vals > 0)]
    lo, hi = (float(np.quantile(vals, 0.01)), float(vals.max())) if vals.size else (1e-3, 1.0)
    return max(lo, hi * 1e-6), max(hi, lo * 10)


def error_density_figure(path: str | os.PathLike, layout: Layout, panels: Mapping[tuple[str, str], Mapping],
                         resolution: float, rows: Sequence[str], cols: Sequence[str], title: str = "",
                         lidar_range: float | None = None, scale: tuple[float, float] | None = None) -> Path:
    """Error maps: ``panels[(row, col)]`` holds ``centres (m, 2)``, ``values (m,)``, ``flagged (m,)``,
    ``zone (m,)`` and ``pins`` (the pinned positions of the averaged datasets). ``scale``: the colour
    range (default :func:`density_scale` of ``panels``)."""
    norm = LogNorm(*(scale or density_scale(panels)))
    w, h = _panel_size(layout)
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(w * len(cols) + 1.0, h * len(rows) + 0.6), squeeze=False)
    sm = None
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            ax = axes[i][j]
            p = panels.get((r, c))
            _bare(ax, layout, f"{r} | {c}")
            if p is None:
                ax.text(0.5, 0.5, "not run", transform=ax.transAxes, ha="center", va="center", fontsize=8)
                continue
            cen = np.asarray(p["centres"], float)
            sm = draw_cells(ax, cen, np.asarray(p["values"], float), resolution, "magma", norm,
                            flagged=p.get("flagged"))
            draw_zone(ax, layout, cen[np.asarray(p["zone"], bool)], resolution, p.get("pins", ()), lidar_range)
            draw_pins(ax, p.get("pins", ()), layout.agent_radius)
            if "label" in p:
                ax.text(0.01, 0.02, p["label"], transform=ax.transAxes, fontsize=6.5, color="w", zorder=9,
                        bbox=dict(facecolor="k", alpha=0.55, pad=1.2, edgecolor="none"))
    return _save_map_grid(fig, axes, sm, "err (dynamic dims, per-dim std units)", title, path)


def delta_figure(path: str | os.PathLike, layouts: Mapping[str, Layout], panels: Mapping[tuple[str, str], Mapping],
                 resolution: float, rows: Sequence[str], cols: Sequence[str], title: str = "") -> Path:
    """Δ(x, y) maps: ``panels[(row, shift)]`` holds ``centres``, ``delta`` (NaN on novel cells),
    ``shifted`` (raw error) and ``novel``; ``layouts[shift]`` is the geometry drawn under it."""
    allv = []
    for p in panels.values():
        d = np.asarray(p["delta"], float)
        allv.append(np.abs(d[np.isfinite(d)]))
        allv.append(np.asarray(p["shifted"], float)[np.asarray(p["novel"], bool)])
    v = np.concatenate(allv) if allv else np.ones(1)
    v = v[np.isfinite(v)]
    vmax = float(np.quantile(v, 0.99)) if v.size else 1.0
    vmax = vmax if vmax > 0 else 1.0
    norm = SymLogNorm(linthresh=max(vmax * 1e-3, 1e-12), vmin=-vmax, vmax=vmax)
    any_layout = next(iter(layouts.values()))
    w, h = _panel_size(any_layout)
    fig, axes = plt.subplots(len(rows), len(cols), figsize=(w * len(cols) + 1.0, h * len(rows) + 0.6), squeeze=False)
    sm = None
    for i, r in enumerate(rows):
        for j, c in enumerate(cols):
            ax = axes[i][j]
            _bare(ax, layouts[c], f"{r} | {c}: Δ = shifted − source")
            p = panels.get((r, c))
            if p is None:
                continue
            novel = np.asarray(p["novel"], bool)
            vals = np.where(novel, np.asarray(p["shifted"], float), np.asarray(p["delta"], float))
            sm = draw_cells(ax, np.asarray(p["centres"], float), vals, resolution, "RdBu_r", norm, hatch=novel)
            if "label" in p:
                ax.text(0.01, 0.02, p["label"], transform=ax.transAxes, fontsize=6.5, zorder=9,
                        bbox=dict(facecolor="w", alpha=0.7, pad=1.2, edgecolor="none"))
    return _save_map_grid(fig, axes, sm, "Δ err (shared cells); raw err on hatched novel cells", title, path)


def regions_figure(path: str | os.PathLike, layout: Layout, centres: np.ndarray, regions: np.ndarray,
                   resolution: float, medians: Mapping[tuple[str, str], Mapping[str, float]],
                   layouts_order: Sequence[str], models: Sequence[str], title: str = "") -> Path:
    """Top: the regions on the geometry. Below: per layout, grouped bars of the median value per
    region and model (``medians[(layout, model)][region]``), log y."""
    w, h = _panel_size(layout, 7.0)
    fig = plt.figure(figsize=(w + 1, h + 2.6 * len(layouts_order)))
    gs = fig.add_gridspec(1 + len(layouts_order), 1, height_ratios=[h] + [2.4] * len(layouts_order))
    ax = fig.add_subplot(gs[0])
    _bare(ax, layout, "give_way regions: wall (grey), connector (gold), notch (red)")
    for c, r in zip(np.asarray(centres), regions):
        ax.add_patch(Rectangle((c[0] - resolution / 2, c[1] - resolution / 2), resolution, resolution,
                               facecolor=REGION_COLORS.get(str(r), "w"), edgecolor="none", alpha=0.8, zorder=1.5))
    regs = list(REGION_COLORS)
    for k, lay_name in enumerate(layouts_order):
        ax = fig.add_subplot(gs[k + 1])
        width = 0.8 / max(1, len(models))
        for mi, m in enumerate(models):
            vals = [medians.get((lay_name, m), {}).get(r, np.nan) for r in regs]
            ax.bar(np.arange(len(regs)) + mi * width, np.nan_to_num(vals, nan=0.0), width,
                   color=MODEL_COLORS.get(m, None), label=m)
        ax.set_xticks(np.arange(len(regs)) + 0.4 - width / 2, regs)
        top = max([v for (ln, _), d in medians.items() if ln == lay_name for v in d.values() if np.isfinite(v)]
                  or [1.0])
        ax.set_yscale("symlog", linthresh=max(top, 1e-12) * 1e-3)    # |Δ| can be exactly 0 (geometry unchanged)
        ax.set_ylabel("median err" if lay_name == "source" else "median |Δ| / novel err", fontsize=7)
        ax.set_title(lay_name, fontsize=8)
        ax.tick_params(labelsize=7)
        if k == 0:
            ax.legend(fontsize=6, ncol=len(models))
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def velocity_split_figure(path: str | os.PathLike, points: Sequence[Mapping], title: str = "") -> Path:
    """R-ICWM − ICWM in log10 velocity error against the region's median training speed, one
    panel per layout; ``points``: dicts with layout, region, sigma, speed, delta_log10."""
    lays = sorted({p["layout"] for p in points}, key=lambda s: (s != "source", s))
    fig, axes = plt.subplots(1, max(1, len(lays)), figsize=(3.6 * max(1, len(lays)), 3.0), squeeze=False)
    markers = {0.01: "o", 0.25: "s", 0.5: "^", 0.75: "D", 0.99: "v"}
    for ax, lay in zip(axes[0], lays):
        for p in (q for q in points if q["layout"] == lay):
            if np.isfinite(p["speed"]) and np.isfinite(p["delta_log10"]):
                ax.scatter(p["speed"], p["delta_log10"], color=REGION_COLORS.get(p["region"], "k"),
                           marker=markers.get(round(float(p["sigma"]), 2), "o"), s=30, edgecolor="k", linewidth=0.4)
        ax.axhline(0, color="k", linewidth=0.6, linestyle=":")
        ax.set_xlabel("median training speed in region (m/s)", fontsize=7)
        ax.set_ylabel("log10 err_vel: R-ICWM − ICWM", fontsize=7)
        ax.set_title(lay, fontsize=8)
        ax.tick_params(labelsize=7)
    handles = [plt.Line2D([], [], marker="o", linestyle="", color=c, label=r) for r, c in REGION_COLORS.items()]
    handles += [plt.Line2D([], [], marker=m, linestyle="", color="k", label=f"σ={s}") for s, m in markers.items()]
    axes[0][-1].legend(handles=handles, fontsize=6, loc="best")
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def ablation_figure(path: str | os.PathLike, rows: Sequence[Mapping], curve: Sequence[Mapping], masks: Sequence[str],
                    title: str = "") -> Path:
    """(a) each mask's relative error over the discovered mask's on the same (obs, architecture, σ,
    seed, evaluation set), per architecture (box + points, log y); (b) corrupted / discovered vs σ,
    median line with IQR band, per (env, obs) group."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    archs = sorted({r["arch"] for r in rows})
    key = ("env", "obs", "arch", "sigma", "seed", "eval_set")
    disc = {tuple(r[k] for k in key): r["rel_error"] for r in rows if r["mask"] == "discovered"}
    short = {"ground_truth": "GT", "discovered": "discovered", "corrupted": "corrupted", "dense": "dense"}
    width = 0.8 / max(1, len(archs))
    for mi, mask in enumerate(masks):
        for k, arch in enumerate(archs):
            v = np.array([r["rel_error"] / disc[tuple(r[q] for q in key)] for r in rows
                          if r["mask"] == mask and r["arch"] == arch and disc.get(tuple(r[q] for q in key), 0) > 0],
                         float)
            v = v[np.isfinite(v) & (v > 0)]
            pos = mi + (k - (len(archs) - 1) / 2) * width
            col = MODEL_COLORS.get(arch, "k")
            if v.size:
                a.boxplot(v, positions=[pos], widths=width * 0.8, showfliers=False, medianprops=dict(color=col))
                a.scatter(np.full(v.size, pos)
                          + np.random.default_rng(mi * 10 + k).uniform(-0.25, 0.25, v.size) * width,
                          v, s=4, color=col, alpha=0.5)
    a.set_xticks(range(len(masks)), [short.get(m, m) for m in masks], fontsize=8)
    a.axhline(1.0, color="k", linestyle=":", linewidth=0.7)
    a.set_yscale("log")
    a.set_ylabel("error / discovered-mask error (paired)", fontsize=8)
    a.set_title("(a) error by mask, relative to discovered", fontsize=9)
    a.legend(handles=[plt.Line2D([], [], color=MODEL_COLORS.get(x, "k"), marker="o", linestyle="", label=x)
                      for x in archs], fontsize=7)
    groups = sorted({(c["env"], c["obs"]) for c in curve})
    for g in groups:
        cs = sorted((c for c in curve if (c["env"], c["obs"]) == g), key=lambda c: c["sigma"])
        s = [c["sigma"] for c in cs]
        line, = b.plot(s, [c["median_ratio"] for c in cs], marker="o", label=f"{g[0]}/{g[1]}")
        b.fill_between(s, [c["q25"] for c in cs], [c["q75"] for c in cs], color=line.get_color(), alpha=0.2)
    b.axhline(1.0, color="k", linestyle=":", linewidth=0.7)
    b.set_xlabel("training σ", fontsize=8)
    b.set_ylabel("corrupted / discovered", fontsize=8)
    b.set_title("(b) corruption cost vs σ (IQR over seeds, archs, eval sets)", fontsize=9)
    if groups:
        b.legend(fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def structure_figure(path: str | os.PathLike, rows: Sequence[Mapping], pairs: Mapping[str, Mapping],
                     title: str = "") -> Path:
    """(a) graph error vs OOD error (log), coloured by σ, one marker per architecture; (b) the
    matched-pair median error ratio of each architecture over AWM with its bootstrap CI."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(10, 3.6))
    markers = {"awm": "x", "icwm": "o", "ricwm": "s", "cvae": "^", "focus": "D", "bcwm": "v"}
    sig = np.array([r["sigma"] for r in rows], float)
    for arch in sorted({r["arch"] for r in rows}):
        sel = [r for r in rows if r["arch"] == arch]
        sc = a.scatter([r["graph_error"] for r in sel], [r["ood_error"] for r in sel], c=[r["sigma"] for r in sel],
                       cmap="viridis", vmin=sig.min() if sig.size else 0, vmax=sig.max() if sig.size else 1,
                       marker=markers.get(arch, "o"), s=18, label=arch)
    if rows:
        fig.colorbar(sc, ax=a, label="training σ")
        a.legend(fontsize=6)
    a.set_yscale("log")
    a.set_xlabel("graph error of the training dataset's discovered mask", fontsize=8)
    a.set_ylabel("OOD error (adversarial, MSE / Var)", fontsize=8)
    a.set_title("(a) structure vs error", fontsize=9)
    names = list(pairs)
    for k, n in enumerate(names):
        p = pairs[n]
        b.errorbar(k, p["median_ratio"], yerr=[[p["median_ratio"] - p["ci_low"]], [p["ci_high"] - p["median_ratio"]]],
                   marker="o", color=MODEL_COLORS.get(n, "k"), capsize=3)
    b.axhline(1.0, color="k", linestyle=":", linewidth=0.7)
    b.set_xticks(range(len(names)), names, fontsize=7)
    b.set_yscale("log")
    b.set_ylabel("median paired error ratio arch / AWM", fontsize=8)
    b.set_title("(b) graph vs no graph (95% bootstrap CI)", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def uncertainty_figure(path: str | os.PathLike, fits: Sequence, trend: Sequence[Mapping],
                       profile: Mapping[str, Mapping[str, np.ndarray]], title: str = "") -> Path:
    """(a) mean cloud width per model ID (light) and OOD (full), log; (b) inflation vs σ with IQR;
    (c) the sorted per-dimension inflation profile (median, IQR)."""
    fig, (a, b, c) = plt.subplots(1, 3, figsize=(13, 3.6))
    models = sorted({f.model for f in fits})
    for k, m in enumerate(models):
        wid = [f.width_id.mean() for f in fits if f.model == m]
        wood = [f.width_ood.mean() for f in fits if f.model == m]
        col = MODEL_COLORS.get(m, "k")
        for off, v, alpha in ((-0.18, wid, 0.35), (0.18, wood, 0.9)):
            bp = a.boxplot(v, positions=[k + off], widths=0.3, patch_artist=True, showfliers=False)
            for box in bp["boxes"]:
                box.set_facecolor(col)
                box.set_alpha(alpha)
    a.set_xticks(range(len(models)), models, fontsize=7)
    a.set_yscale("log")
    a.set_ylabel("mean cloud width (normalized units)", fontsize=8)
    a.set_title("(a) width: ID light, OOD full", fontsize=9)
    for m in models:
        t = sorted((r for r in trend if r["model"] == m), key=lambda r: r["sigma"])
        if not t:
            continue
        s = [r["sigma"] for r in t]
        b.plot(s, [r["median"] for r in t], marker="o", color=MODEL_COLORS.get(m, "k"), label=m)
        b.fill_between(s, [r["q25"] for r in t], [min(r["q75"], 8.0) for r in t], color=MODEL_COLORS.get(m, "k"),
                       alpha=0.15)
    b.axhline(1.0, color="k", linestyle="--", linewidth=0.7)
    b.set_xlabel("training σ", fontsize=8)
    b.set_ylabel("inflation OOD / ID", fontsize=8)
    b.set_title("(b) inflation vs σ (IQR clipped at 8x)", fontsize=9)
    b.legend(fontsize=6)
    for m, p in profile.items():
        col = MODEL_COLORS.get(m, "k")
        c.plot(p["rank"], p["median"], color=col, label=m)
        c.fill_between(p["rank"], p["q25"], p["q75"], color=col, alpha=0.15)
    c.axhline(1.5, color="r", linestyle=":", linewidth=0.7)
    c.axhline(1.0, color="k", linestyle="--", linewidth=0.7)
    c.set_yscale("log")
    c.set_xlabel("dimension rank (sorted by inflation, 0 = largest)", fontsize=8)
    c.set_ylabel("inflation", fontsize=8)
    c.set_title("(c) sorted per-dimension profile (1.5x dotted)", fontsize=9)
    c.legend(fontsize=6)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


def cloud_scene_figure(path: str | os.PathLike, layouts: Mapping[str, Layout], scenes: Sequence[Mapping],
                       title: str = "") -> Path:
    """Spine-and-cloud draws of each agent's next position over the scene: ``scenes`` are dicts
    with ``label``, ``layout`` (key of ``layouts``), ``state`` (name -> value of s_t), ``draws``
    ``(n_draws, n_agents, 2)`` and ``truth`` ``(n_agents, 2)``, ``color``."""
    cols = max(1, len(scenes))
    w, h = _panel_size(next(iter(layouts.values())), 4.6)
    fig, axes = plt.subplots(1, cols, figsize=(w * cols, h + 0.4), squeeze=False)
    for ax, sc in zip(axes[0], scenes):
        plot_layout(layouts[sc["layout"]], ax=ax, state=sc["state"], title=sc["label"])
        d = np.asarray(sc["draws"], float)
        for i in range(d.shape[1]):
            ax.scatter(d[:, i, 0], d[:, i, 1], s=2, color=sc.get("color", "tab:red"), alpha=0.25, zorder=9)
            ax.plot(*np.asarray(sc["truth"])[i], marker="+", color="k", markersize=9, zorder=10)
    if title:
        fig.suptitle(title, fontsize=10)
    return _save(fig, path)


__all__ = ["ablation_figure", "cloud_scene_figure", "delta_figure", "draw_cells", "draw_pins", "draw_zone",
           "density_scale", "error_density_figure", "regions_figure", "structure_figure", "uncertainty_figure",
           "velocity_split_figure"]
