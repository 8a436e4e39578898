"""The out-of-distribution analyses of a finished sweep (issue 13), run by
``python -m experiments.run --env ENV --profile P --analysis NAME|all``.

``ANALYSES[name](ctx)`` takes the pipeline's :class:`icwm_mj.sweep.context.SweepContext`, reads the
sweep's frozen datasets, masks, models and ground truth through it, does its own work in cached,
content-addressed analysis cells (``ctx.run_cell``: a rerun computes only what is missing), adds
its rows to the results table, writes its figures to ``ctx.figures_dir`` and its tables
(``NAME.csv``) and summary (``NAME.json``) to ``ctx.results_dir``, every file named after the
analysis. :func:`report_sections` renders the summaries as Markdown, our numbers beside the paper's.

* ``error-density``: per-cell error maps of every model on the grid probes (collected here, once
  per observation mode), zone ratio r_z with its test, BH-flagged cells; persistence and the linear
  fit on the same probes beside every model.
* ``layout-shift``: the same models on the env's shifted layouts; ρ_dyn, ρ_pos; Δ(x, y); novel cells;
  give_way's regions and the velocity-channel split.
* ``mask-ablation``: ICWM and R-ICWM retrained under the ground-truth, corrupted and dense masks
  beside the sweep's discovered-mask models (same data, config and seeds); the matrix gate too.
* ``structure``: graph error vs OOD error over the sweep's models; σ conditioning, AWM placebo,
  matched pairs, the cell-paired ICWM/AWM ratio on the shifted layouts.
* ``uncertainty``: spine-and-cloud fits (C-VAE: its posterior) in vs out of distribution.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from icwm_mj.envs.navigation import LIDAR_RANGE
from icwm_mj.evaluation import ablation as abl
from icwm_mj.evaluation import error_density as ed
from icwm_mj.evaluation import layout_shift as ls
from icwm_mj.evaluation import structure as st
from icwm_mj.evaluation import uncertainty as un
from icwm_mj.io import atomic_write_text
from icwm_mj.sweep.report import fmt, uniform_tables

VERSION = 1
FIG_SIGMAS = (0.01, 0.5, 0.99)
"""σ values drawn in the map figures (the paper's rows); every σ of the sweep is tabulated."""
MATRIX_SIGMAS = (0.01, 0.5, 0.99)
"""σ values at which the mask ablation is repeated with the matrix gate (first obs mode only) when the
sweep has no matrix-gate models of its own (``icwm_matrix``)."""
UNCERTAINTY_SIGMAS = (0.0, 0.01, 0.5, 0.99)
"""σ of the spine-and-cloud fits (σ = 0: FOCUS and BC-WM)."""
ABLATION_SIGMAS: tuple[float, ...] | None = None
"""Restrict the mask ablation's retraining to these σ (None: every σ of the sweep; ``--ablation-sigmas``)."""
ANALYSIS_REPLICATES: int | None = None
"""The analyses use the models of the first this many replicates of each (obs, regime, σ) cell
(None: all; ``--replicates``): the retraining and cloud fits cost per model cell."""
MODEL_ORDER = ("icwm", "icwm_matrix", "ricwm", "ricwm_matrix", "awm", "cvae", "focus", "bcwm")
ABLATION_MODELS = ("icwm", "icwm_matrix", "ricwm")
"""The models the mask ablation retrains under each mask (R-ICWM with the matrix gate costs ~4x ICWM per
training, measured on give_way: 69 s vs 10-20 s, so it is left out of the three retrained arms)."""
NAMES = {"icwm": "ICWM", "ricwm": "R-ICWM", "icwm_matrix": "ICWM (matrix gate)",
         "ricwm_matrix": "R-ICWM (matrix gate)", "awm": "AWM", "cvae": "C-VAE", "focus": "FOCUS", "bcwm": "BC-WM",
         "persistence": "persistence", "linear": "linear"}


# ==================================================================== helpers
def _settings(ctx) -> dict[str, Any]:
    """Probe and test sizes: the paper's for a sweep at the paper's cardinalities, else the smoke
    collect profile's (coarser grid, 4 transitions per cell) and smaller tests."""
    from icwm_mj.collect import PROFILES

    reg = ctx.profile.regimes[0]
    smoke = ctx.profile.name == "smoke" or bool(getattr(reg, "transitions", None))
    cp = PROFILES["smoke" if smoke else reg.collect_profile]
    # the cloud's autoregressive sampling costs ~1 ms per draw on a busy 2-core machine: the paper's
    # 1,000 draws of one transition become 200 draws of each of 24 (smoke: 50 of 8); the cloud trains
    # on at most 4,000 transitions for 15 epochs (early stopping, patience 5)
    return {"per_cell": cp.probe_per_cell, "coarsen": cp.probe_coarsen, "n_permutations": 100 if smoke else 500,
            "q": 0.05, "n_draws": 50 if smoke else 200, "n_id": 8 if smoke else 24,
            "n_ood": 8 if smoke else 24, "cloud_epochs": 3 if smoke else 15, "cloud_max_fit": 2000 if smoke else 4000}


def _cell(name: str, config: dict, inputs: dict):
    from icwm_mj.sweep.cells import Cell

    return Cell(f"analysis:{name}", dict(config), dict(inputs))


def _run(ctx, name: str, config: dict, inputs: dict, work: Callable, label: str = "", tags: dict | None = None):
    """Run the cached analysis cell; returns (rows, folder)."""
    rows = ctx.run_cell(name, config, inputs, work, label=label or name, tags=tags)
    return rows, ctx.store.path(_cell(name, config, inputs))


def _f(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v


def _write_csv(path: Path, rows: Sequence[dict]) -> None:
    if not rows:
        atomic_write_text(path, "")
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _coverage(ctx) -> str:
    """Which of the sweep's model cells were finished when the analysis ran."""
    allm = ctx.cells("model", done=False)
    done = ctx.cells("model")
    groups = sorted({(c.tags["obs"], c.tags["regime"]) for c in done})
    parts = [f"{o}/{r}: σ = "
             f"""{', '.join(f'{x:g}' for x in sorted({c.tags['sigma'] for c in done
                                                      if (c.tags['obs'], c.tags['regime']) == (o, r)}))}"""
             for o, r in groups]
    return (f"*Coverage: {len(done)} of the sweep's {len(allm)} model cells were finished "
            f"({'; '.join(parts) or 'none'}); profile `{ctx.profile.name}`"
            + (f"; this analysis uses the models of replicates 0–{ANALYSIS_REPLICATES - 1} of each cell"
               if ANALYSIS_REPLICATES is not None else "") + ".*")


def _write_summary(ctx, name: str, summary: dict) -> None:
    """Write ``NAME.json`` and ``NAME.md`` (its report section) and hand the section to the context
    (``report.md``)."""
    summary["coverage"] = _coverage(ctx)
    atomic_write_text(ctx.results_dir / f"{name}.json", json.dumps(summary, indent=1, default=_jsonable))
    text = render_section(ctx, name)
    if hasattr(ctx, "add_report_section"):
        title, _ = SECTIONS[name]
        ctx.add_report_section(f"{title} (`--analysis {name}`)", text)


def render_section(ctx, name: str) -> str:
    """The Markdown section of analysis ``name`` from its ``NAME.json``; also written to ``NAME.md``."""
    title, fn = SECTIONS[name]
    s = json.loads((ctx.results_dir / f"{name}.json").read_text())
    cov = s.get("coverage", "*Coverage: the models listed are the sweep's cells finished when the analysis ran.*")
    text = cov + "\n\n" + fn(ctx, s)
    atomic_write_text(ctx.results_dir / f"{name}.md", uniform_tables(f"## {title} (`--analysis {name}`)\n\n{text}\n"))
    return text


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    return str(o)


def _model_cells(ctx, **tags) -> list:
    cells = [c for c in ctx.cells("model", **tags)
             if ANALYSIS_REPLICATES is None or c.tags.get("replicate", 0) < ANALYSIS_REPLICATES]
    return sorted(cells, key=lambda c: (c.tags["obs"], c.tags["regime"], c.tags.get("replicate", 0),
                                        MODEL_ORDER.index(c.tags["model"]) if c.tags["model"] in MODEL_ORDER else 99,
                                        c.tags["sigma"]))


def _eval_inputs(ctx, obs: str, agents: int) -> dict[str, str]:
    out = {}
    for kind in ctx.profile.eval_sets:
        found = ctx.cells("dataset", kind=kind, obs=obs, agents=agents)
        if found:
            out[kind] = found[0].key
    return out


def _base_layout(env: str, agents: int):
    from icwm_mj.envs.registry import resolve_layout

    return resolve_layout(env, None, agents)


def _shifted_layout(env: str, agents: int, shift: str | None):
    from icwm_mj.scenes.shifts import SHIFTS

    base = _base_layout(env, agents)
    return base if shift is None else SHIFTS[env][shift](base)


def _shifts(env: str) -> list[str]:
    from icwm_mj.scenes.shifts import SHIFTS

    return list(SHIFTS.get(env, {}))


# ---- probes --------------------------------------------------------------------------------------
def probe_cell(ctx, obs: str, agents: int, shift: str | None = None):
    """The cached grid probes of (obs, layout) as an analysis cell; returns the Cell."""
    s = _settings(ctx)
    config = {"env": ctx.env, "obs": obs, "agents": agents, "shift": shift, "per_cell": s["per_cell"],
              "coarsen": s["coarsen"], "seed": ctx.profile.seed, "version": VERSION}

    def work(folder: Path, config: dict, ins: dict) -> list:
        from icwm_mj.collect import collect_probes

        lay = _shifted_layout(config["env"], config["agents"], config["shift"])
        collect_probes(config["env"], folder, obs=config["obs"], n_agents=config["agents"],
                       per_cell=config["per_cell"], coarsen=config["coarsen"], seed=config["seed"], layout=lay,
                       progress=False)
        return []

    _run(ctx, "probes", config, {}, work, label=f"probes {ctx.env}/{obs}/{shift or 'default'}")
    return _cell("probes", config, {})


# ---- error maps of one model on one probe set ------------------------------------------------------
MAP_FIELDS = ("centres", "cells", "err", "err_pos", "err_vel", "zone", "p_values", "flagged")


def map_cell(ctx, model, probes, flag: bool):
    """Per-cell errors of ``model`` (a model cell) and of persistence and the linear fit on the
    probes (an analysis cell), cached; returns the Cell (its folder holds ``maps.npz``)."""
    s = _settings(ctx)
    config = {"flag": bool(flag), "n_permutations": s["n_permutations"], "q": s["q"],
              "val_fraction": model.config["val_fraction"], "version": VERSION}
    inputs = {"model": model.key, "probes": probes.key, "train": model.inputs["train"]}

    def work(folder: Path, config: dict, ins: dict) -> list:
        import torch

        from icwm_mj.collect import load_dataset
        from icwm_mj.evaluation.baselines import Ridge, persistence
        from icwm_mj.scenes.layout import Layout
        from icwm_mj.sweep import stages

        torch.set_num_threads(1)
        net = stages.load_cell_model(ins["model"])
        fit, _ = stages.split_train_val(stages.load_cell_dataset(ins["train"]).transitions(), config["val_fraction"])
        sigma = fit.next_states.std(axis=0)
        ridge = Ridge().fit(fit)
        arrays: dict[str, np.ndarray] = {"sigma": sigma}
        for k, path in enumerate(sorted(Path(ins["probes"]).glob("probe-pin*.arrow"))):
            ds = load_dataset(path)
            grid = ed.ProbeGrid.from_manifest(ds.manifest)
            lay = Layout.from_dict(ds.manifest["layout"])
            tr = ds.transitions()
            preds = {"model": net.predict_dataset(tr), "persistence": persistence(tr.states),
                     "linear": ridge.predict_dataset(tr)}
            arrays[f"pin/{k}"] = grid.pin_position
            arrays[f"meta/{k}"] = np.array([grid.resolution, grid.per_cell, grid.pinned, grid.sweep,
                                            *grid.grid_shape], dtype=np.float64)
            for who, pred in preds.items():
                em = ed.error_map(pred, tr.next_states, sigma, ds.schema, grid, lay,
                                  flag=config["flag"] and who == "model", q=config["q"],
                                  n_permutations=config["n_permutations"], seed=k)
                arrays[f"{who}/{k}/centres"] = grid.centres
                arrays[f"{who}/{k}/cells"] = grid.cells
                for fld in ("err", "err_pos", "err_vel", "zone"):
                    arrays[f"{who}/{k}/{fld}"] = np.asarray(getattr(em, fld))
                if em.p_values is not None:
                    arrays[f"{who}/{k}/p_values"] = em.p_values
                    arrays[f"{who}/{k}/flagged"] = em.flagged
        buf = io.BytesIO()
        np.savez(buf, **arrays)
        from icwm_mj.io import atomic_write_bytes
        atomic_write_bytes(folder / "maps.npz", buf.getvalue())
        return []

    _run(ctx, "error-map", config, inputs, work, label=f"maps {model.label} on "
                                                       f"{probes.config.get('shift') or 'default'}")
    return _cell("error-map", config, inputs)


def load_maps(folder: Path) -> dict[str, list[ed.ErrorMap]]:
    """``{"model" | "persistence" | "linear": [ErrorMap per pinned dataset]}`` of a map cell."""
    z = np.load(Path(folder) / "maps.npz", allow_pickle=False)
    out: dict[str, list[ed.ErrorMap]] = {}
    k = 0
    while f"pin/{k}" in z:
        res, per, pinned, sweep, ny, nx = z[f"meta/{k}"]
        for who in ("model", "persistence", "linear"):
            grid = ed.ProbeGrid(z[f"{who}/{k}/centres"], z[f"{who}/{k}/cells"], (int(ny), int(nx)), float(res),
                                int(per), int(pinned), int(sweep), z[f"pin/{k}"])
            pv = z[f"{who}/{k}/p_values"] if f"{who}/{k}/p_values" in z else None
            fl = z[f"{who}/{k}/flagged"].astype(bool) if f"{who}/{k}/flagged" in z else None
            out.setdefault(who, []).append(ed.ErrorMap(grid, z[f"{who}/{k}/err"], z[f"{who}/{k}/err_pos"],
                                                       z[f"{who}/{k}/err_vel"], z[f"{who}/{k}/zone"].astype(bool),
                                                       pv, fl))
        k += 1
    return out


def _maps_for(ctx, model, shift: str | None, flag: bool) -> dict[str, list[ed.ErrorMap]]:
    probes = probe_cell(ctx, model.tags["obs"], model.tags["agents"], shift)
    return load_maps(ctx.store.path(map_cell(ctx, model, probes, flag)))


def _row_base(m) -> dict[str, Any]:
    t = m.tags
    return {"obs": t["obs"], "agents": t["agents"], "regime": t["regime"], "replicate": t.get("replicate", 0),
            "sigma": float(t["sigma"]), "model": t["model"], "mask": t.get("mask"), "dataset": m.inputs.get("train"),
            "cell": m.key}


def _sigma_label(s: float) -> str:
    return f"σ={s:g}"


# ==================================================================== error-density
def error_density(ctx) -> dict:
    """Per-cell error maps, r_z, flagged cells and the paper's table for every model of the sweep."""
    from icwm_mj.viz.ood import density_scale, error_density_figure

    models = _model_cells(ctx)
    rows, table, panels, owner = [], [], {}, {}
    layout = _base_layout(ctx.env, ctx.profile.agents[0])
    res = None
    for m in models:
        maps = _maps_for(ctx, m, None, flag=True)
        s = {who: ed.summarize_maps(v) for who, v in maps.items()}
        base = _row_base(m)
        for metric in ("err", "err_pos", "r_z"):
            rows.append({**base, "metric": f"error_density_{metric}", "value": s["model"][metric],
                         "persistence": s["persistence"][metric], "linear": s["linear"][metric],
                         "n": int(s["model"]["n_cells"]),
                         "p_zone": s["model"]["p_zone"], "flagged_share": s["model"].get("flagged_share"),
                         "flagged_share_zone": s["model"].get("flagged_share_zone")})
        table.append({**{k: base[k] for k in ("obs", "regime", "sigma", "model")},
                      **{f"model_{k}": v for k, v in s["model"].items()},
                      "persistence_err": s["persistence"]["err"], "persistence_r_z": s["persistence"]["r_z"],
                      "linear_err": s["linear"]["err"], "linear_r_z": s["linear"]["r_z"]})
        if m.tags["agents"] == ctx.profile.agents[0] and (m.tags["sigma"] in FIG_SIGMAS or m.tags["sigma"] == 0.0):
            cen, vals, flagged = ed.merged_cells(maps["model"])
            zone = ed.interaction_zone(layout, cen, maps["model"][0].grid.pin_position)
            res = maps["model"][0].grid.resolution
            key = (f"{NAMES.get(m.tags['model'], m.tags['model'])} {_sigma_label(m.tags['sigma'])}",
                   f"{m.tags['obs']} / {m.tags['regime']}")
            owner[key] = m.tags["model"]
            panels[key] = {
                "centres": cen, "values": vals, "flagged": flagged, "zone": zone,
                "pins": [mp.grid.pin_position for mp in maps["model"]],
                "label": f"e={fmt(s['model']['err'])} r_z={fmt(s['model']['r_z'], 2)} "
                         f"(persist. e={fmt(s['persistence']['err'])})"}
    ctx.add_rows("error-density", rows)
    _write_csv(ctx.results_dir / "error-density.csv", table)
    figs = []
    if panels:            # one page per model (rows σ, columns obs / regime), one colour scale for all pages
        col_labels = list(dict.fromkeys(k[1] for k in panels))
        lidar = LIDAR_RANGE if ctx.env == "navigation" else None
        scale = density_scale(panels)
        for model in dict.fromkeys(owner.values()):
            mine = {k: v for k, v in panels.items() if owner[k] == model}
            figs.append(error_density_figure(
                ctx.figures_dir / f"error-density-{model}.png", layout, mine, res,
                list(dict.fromkeys(k[0] for k in mine)), col_labels, scale=scale, lidar_range=lidar,
                title=f"{ctx.env}: per-cell error of the frozen {NAMES.get(model, model)} models on the grid probes"))
    summary = {"env": ctx.env, "profile": ctx.profile.name, "settings": _settings(ctx), "table": table,
               "figures": [f.name for f in figs]}
    _write_summary(ctx, "error-density", summary)
    return summary


# ==================================================================== layout-shift
def _concat_surfaces(surfs: Sequence[ls.DeltaSurface]) -> ls.DeltaSurface:
    return ls.DeltaSurface(np.concatenate([s.centres for s in surfs]), np.concatenate([s.delta for s in surfs]),
                           np.concatenate([s.shifted for s in surfs]), np.concatenate([s.novel for s in surfs]),
                           np.concatenate([s.source_index for s in surfs]))


def _merge_by_centre(centres: np.ndarray, values: np.ndarray,
                     flags: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    keyed: dict[tuple[float, float], list] = {}
    for c, v, f in zip(centres, values, flags):
        e = keyed.setdefault((round(float(c[0]), 6), round(float(c[1]), 6)), [[], False])
        e[0].append(v)
        e[1] |= bool(f)
    cen = np.array(list(keyed), dtype=float).reshape(-1, 2)
    vals = np.array([np.nanmean(v[0]) if np.isfinite(v[0]).any() else np.nan for v in keyed.values()])
    return cen, vals, np.array([v[1] for v in keyed.values()], bool)


def layout_shift(ctx) -> dict:
    """ρ_dyn/ρ_pos on every shifted layout, Δ(x, y), novel cells, regions and the velocity split."""
    from icwm_mj.viz.ood import delta_figure

    shifts = _shifts(ctx.env)
    agents = ctx.profile.agents[0]
    source_layout = _base_layout(ctx.env, agents)
    layouts = {sh: _shifted_layout(ctx.env, agents, sh) for sh in shifts}
    models = _model_cells(ctx, agents=agents)
    rows, ratios, novel, region_rows, dpanels = [], [], [], [], {}
    surfaces: dict[tuple, dict[str, ls.DeltaSurface]] = {}
    source_maps: dict[str, dict[str, list[ed.ErrorMap]]] = {}
    shifted_maps: dict[tuple[str, str], dict[str, list[ed.ErrorMap]]] = {}
    res = None
    for m in models:
        src = _maps_for(ctx, m, None, flag=True)
        source_maps[m.key] = src
        base = _row_base(m)
        for sh in shifts:
            shm = _maps_for(ctx, m, sh, flag=False)
            shifted_maps[(m.key, sh)] = shm
            rat = {who: ls.generalization_ratios(src[who], shm[who]) for who in src}
            for metric in ("rho_dyn", "rho_pos"):
                rows.append({**base, "metric": f"layout_shift_{metric}", "value": getattr(rat["model"], metric),
                             "persistence": getattr(rat["persistence"], metric),
                             "linear": getattr(rat["linear"], metric),
                             "shift": sh})
            ratios.append({**{k: base[k] for k in ("obs", "regime", "sigma", "model")}, "shift": sh,
                           **{k: v for k, v in dataclasses.asdict(rat["model"]).items()},
                           "persistence_rho_dyn": rat["persistence"].rho_dyn, "linear_rho_dyn": rat["linear"].rho_dyn})
            to_src = ls.to_source_map(ctx.env, sh, source_layout)
            per = {fld: _concat_surfaces([ls.delta_surface(a, b, to_src, fld)
                                          for a, b in zip(src["model"], shm["model"])])
                   for fld in ("err", "err_vel")}
            surfaces[(m.key, sh)] = per
            ns = ls.novel_cell_summary(per["err"])
            novel.append({**{k: base[k] for k in ("obs", "regime", "sigma", "model")}, "shift": sh,
                          **dataclasses.asdict(ns)})
            res = src["model"][0].grid.resolution
            if (m.tags["obs"] == ctx.profile.obs[0] and m.tags["regime"] == ctx.profile.regimes[0].name
                    and m.tags["sigma"] in FIG_SIGMAS and m.tags["model"] in ("icwm", "ricwm", "awm", "cvae")):
                s_ = per["err"]
                val = np.where(s_.novel, np.nan, s_.delta)
                cen, d, _ = _merge_by_centre(s_.centres, val, s_.novel)
                _, raw, nov = _merge_by_centre(s_.centres, s_.shifted, s_.novel)
                dpanels[(f"{NAMES[m.tags['model']]} {_sigma_label(m.tags['sigma'])}", sh)] = {
                    "centres": cen, "delta": d, "shifted": raw, "novel": nov,
                    "label": f"ρ_dyn={fmt(rat['model'].rho_dyn, 2)} ρ_pos={fmt(rat['model'].rho_pos, 2)}"
                             + (f" novel/shared={fmt(ns.ratio, 2)}" if ns.n_novel else "")}
    ctx.add_rows("layout-shift", rows)
    _write_csv(ctx.results_dir / "layout-shift.csv", ratios)
    _write_csv(ctx.results_dir / "layout-shift-novel.csv", novel)
    figs = []
    if dpanels:
        figs.append(delta_figure(ctx.figures_dir / "layout-shift-delta.png", layouts, dpanels, res,
                                 list(dict.fromkeys(k[0] for k in dpanels)), shifts,
                                 title=f"{ctx.env}: where the shift bites, Δ(x, y) = err_shifted − err_source "
                                       f"({ctx.profile.obs[0]}, {ctx.profile.regimes[0].name})").name)
    velocity = []
    if ctx.env == "give_way":
        region_rows, velocity, fig_r, fig_v = _give_way_regions(ctx, models, source_maps, shifted_maps, surfaces,
                                                                 source_layout, shifts)
        figs += [f for f in (fig_r, fig_v) if f]
        _write_csv(ctx.results_dir / "layout-shift-regions.csv", region_rows)
        _write_csv(ctx.results_dir / "layout-shift-velocity.csv", velocity)
    summary = {"env": ctx.env, "shifts": shifts, "ratios": ratios, "novel": novel, "regions": region_rows,
               "velocity": velocity, "figures": figs}
    _write_summary(ctx, "layout-shift", summary)
    return summary


def _give_way_regions(ctx, models, source_maps, shifted_maps, surfaces, source_layout, shifts):
    """Region medians per layout and model (σ = the smallest figure σ), and the velocity split."""
    from icwm_mj.viz.ood import regions_figure, velocity_split_figure

    obs0, reg0 = ctx.profile.obs[0], ctx.profile.regimes[0].name
    sel = [m for m in models if m.tags["obs"] == obs0 and m.tags["regime"] == reg0]
    sig_fig = min((m.tags["sigma"] for m in sel if m.tags["sigma"] > 0), default=None)
    region_rows, medians = [], {}
    for m in sel:
        src = source_maps[m.key]["model"]
        cen = np.concatenate([mp.grid.centres for mp in src])
        lab = ls.region_labels(source_layout, cen)
        med = ls.region_medians(np.concatenate([mp.err for mp in src]), lab)
        region_rows.append({"layout": "source", "model": m.tags["model"], "sigma": m.tags["sigma"], **med})
        if m.tags["sigma"] == sig_fig:
            medians[("source", m.tags["model"])] = med
        for sh in shifts:
            s_ = surfaces[(m.key, sh)]["err"]
            lay = _shifted_layout(ctx.env, m.tags["agents"], sh)
            lab = ls.region_labels(lay, s_.centres)
            val = np.where(s_.novel, s_.shifted, np.abs(s_.delta))
            med = ls.region_medians(val, lab)
            region_rows.append({"layout": sh, "model": m.tags["model"], "sigma": m.tags["sigma"], **med})
            if m.tags["sigma"] == sig_fig:
                medians[(sh, m.tags["model"])] = med
    fig_r = None
    if sel and sig_fig is not None:
        c0 = np.concatenate([mp.grid.centres for mp in source_maps[sel[0].key]["model"]])
        c0, _, _ = _merge_by_centre(c0, np.zeros(len(c0)), np.zeros(len(c0), bool))
        fig_r = regions_figure(ctx.figures_dir / "layout-shift-regions.png", source_layout, c0,
                               ls.region_labels(source_layout, c0), source_maps[sel[0].key]["model"][0].grid.resolution,
                               medians, ["source", *shifts], [k for k in MODEL_ORDER if ("source", k) in medians],
                               title=f"give_way by region at σ={sig_fig:g} ({obs0}): source err, "
                                     "|Δ| on shared cells, raw err on novel cells").name
    # velocity channel: R-ICWM − ICWM per region vs the region's training speed
    velocity = []
    by_sigma = {}
    for m in sel:
        by_sigma.setdefault(m.tags["sigma"], {})[m.tags["model"]] = m
    for sigma, ms in sorted(by_sigma.items()):
        if "icwm" not in ms or "ricwm" not in ms:
            continue
        tr = ctx.dataset(ms["icwm"]).transitions()
        speeds = ls.training_speed_by_region(tr.states, ctx.dataset(ms["icwm"]).schema, source_layout)
        for lay_name in ["source", *shifts]:
            if lay_name == "source":
                a, b = source_maps[ms["ricwm"].key]["model"], source_maps[ms["icwm"].key]["model"]
                lay = source_layout
            else:
                a, b = (shifted_maps[(ms["ricwm"].key, lay_name)]["model"],
                        shifted_maps[(ms["icwm"].key, lay_name)]["model"])
                lay = _shifted_layout(ctx.env, ms["icwm"].tags["agents"], lay_name)
            cen = np.concatenate([mp.grid.centres for mp in a])
            d = ls.velocity_split(np.concatenate([mp.err_vel for mp in a]), np.concatenate([mp.err_vel for mp in b]),
                                  ls.region_labels(lay, cen))
            for region, v in d.items():
                velocity.append({"layout": lay_name, "sigma": sigma, "region": region, "speed": speeds[region],
                                 "delta_log10": v})
    fig_v = None
    if velocity:
        fig_v = velocity_split_figure(ctx.figures_dir / "layout-shift-velocity.png", velocity,
                                      title=f"give_way ({obs0}): R-ICWM − ICWM on the velocity dims vs "
                                            "training speed").name
    return region_rows, velocity, fig_r, fig_v


# ==================================================================== mask-ablation
def _truth_mask(truth, dataset, like):
    """The ground truth's ``typical`` graph as a world-model mask over the full inputs: a derived
    input (``rel.*``, goal offsets, lidar) takes the truth's own row, measured by intervening on
    it (the simulator never reads one, so it is closed), not its sources'."""
    from icwm_mj.discovery import LaggedMask
    from icwm_mj.discovery.mask import soft_mask
    from icwm_mj.discovery.view import discovery_view, expand_mask

    view = discovery_view(dataset.schema, dataset.action_schema)

    def mask(inputs):
        adj = np.asarray(truth.sub("typical", inputs, view.state_names), bool)
        p = np.where(adj, 0.0, 1.0)
        return LaggedMask(inputs=tuple(inputs), outputs=tuple(view.state_names), p_values=p,
                          soft=soft_mask(p, like.alpha, like.kappa, like.eps), binary=adj, alpha=like.alpha,
                          kappa=like.kappa, eps=like.eps, lag=1)

    return expand_mask(mask(view.names), view, mask(view.tested))


def ablation_cell(ctx, model, arm: str, gate: str, seed: int = 0):
    """Train (arms ground_truth / corrupted / dense, or reuse the sweep's model for discovered with
    the input gate) and evaluate on the evaluation sets; rows of relative error per member."""
    evals = _eval_inputs(ctx, model.tags["obs"], model.tags["agents"])
    truth = ctx.cells("truth", obs=model.tags["obs"], agents=model.tags["agents"])[0]
    reuse = arm == "discovered" and gate == model.config["model_config"].get("gate", "input")
    mcfg = dict(model.config["model_config"], gate=gate)
    config = {"arm": arm, "gate": gate, "kind": model.config["kind"], "model_config": mcfg,
              "train_config": model.config["train_config"], "mask_kind": model.config.get("mask_kind") or "soft",
              "val_fraction": model.config["val_fraction"], "soften": 0.3, "flip": 0.3, "corruption_seed": seed,
              "reuse": reuse, "version": VERSION}
    inputs = {"train": model.inputs["train"], "mask": model.inputs["mask"], "truth": truth.key, **evals}
    if reuse:
        inputs["model"] = model.key
    tags = {**model.tags, "arm": arm, "gate": gate}
    base = _row_base(model)

    def work(folder: Path, config: dict, ins: dict) -> list:
        import torch

        from icwm_mj.evaluation.baselines import Ridge, persistence
        from icwm_mj.evaluation.metrics import delta_variance
        from icwm_mj.models import ModelConfig, TrainConfig, make_model
        from icwm_mj.sweep import stages

        torch.set_num_threads(1)
        ds = stages.load_cell_dataset(ins["train"])
        fit, val = stages.split_train_val(ds.transitions(), config["val_fraction"])
        disc = stages.load_cell_mask(ins["mask"])
        if config["reuse"]:
            net = stages.load_cell_model(ins["model"])
            mask = disc.soft
        else:
            mat = {"ground_truth": lambda: _truth_mask(stages.load_cell_truth(ins["truth"]), ds, disc).soft,
                   "discovered": lambda: np.asarray(disc.soft),
                   "corrupted": lambda: abl.corrupt_mask(disc.soft if config["gate"] == "matrix"
                                                          else np.asarray(disc.soft).max(axis=1),
                                                          config["soften"], config["flip"], config["corruption_seed"]),
                   "dense": lambda: np.ones(len(disc.inputs))}[config["arm"]]()
            mask = np.asarray(mat, dtype=float)
            net = make_model(config["kind"], ModelConfig(**config["model_config"]),
                             TrainConfig(**config["train_config"]))
            net.fit(fit, val, mask=mask)
            net.save(folder / "model")
        ridge = Ridge().fit(fit)
        gate_vec = np.asarray(mask, float) if np.ndim(mask) == 1 else np.asarray(mask, float).max(axis=1)
        rows = []
        seed0 = net.train_config.seed
        for name, path in ins.items():
            if name in ("train", "mask", "truth", "model"):
                continue
            test = stages.load_cell_dataset(path).transitions()
            members = net.predict_members(test.states, test.actions, net.history_for(test))
            pers = delta_variance(persistence(test.states), test.next_states)
            lin = delta_variance(ridge.predict_dataset(test), test.next_states)
            for k in range(members.shape[0]):
                rows.append({**base, "mask": config["arm"], "gate": config["gate"], "arch": config["kind"],
                             "eval_set": name, "member": k, "seed": seed0 + k, "metric": "ablation_rel_error",
                             "value": delta_variance(members[k], test.next_states), "persistence": pers, "linear": lin,
                             "n": int(test.n), "open_share": abl.open_share(gate_vec)})
        return rows

    rows, _ = _run(ctx, "mask-ablation", config, inputs, work, label=f"ablation {arm}/{gate} {model.label}", tags=tags)
    return [{**r, "env": ctx.env, "rel_error": r["value"]} for r in rows]


def mask_ablation(ctx) -> dict:
    """Ground truth / discovered / corrupted / dense masks x ICWM and R-ICWM x σ x members."""
    from icwm_mj.viz.ood import ablation_figure

    regime = ctx.profile.regimes[0].name
    all_rows = []
    swept_matrix = "icwm_matrix" in ctx.profile.models
    for m in _model_cells(ctx, regime=regime):
        if m.tags["model"] not in ABLATION_MODELS or m.tags["sigma"] == 0.0 or "mask" not in m.inputs:
            continue
        if ABLATION_SIGMAS is not None and m.tags["sigma"] not in ABLATION_SIGMAS:
            continue
        gate = m.config["model_config"].get("gate", "input")
        for arm in abl.MASKS:
            all_rows += ablation_cell(ctx, m, arm, gate)
        if (not swept_matrix and m.tags["model"] == "icwm" and m.tags["obs"] == ctx.profile.obs[0]
                and m.tags["sigma"] in MATRIX_SIGMAS):
            for arm in abl.MASKS:
                all_rows += ablation_cell(ctx, m, arm, "matrix")
    inp = [r for r in all_rows if r["gate"] == "input"]
    mat = [r for r in all_rows if r["gate"] == "matrix"]
    groups = [g.row() for g in abl.ablation_summary(inp)]
    per_eval = {ev: [g.row() for g in abl.ablation_summary([r for r in inp if r["eval_set"] == ev])]
                for ev in sorted({r["eval_set"] for r in inp})}
    per_arch = {a: [g.row() for g in abl.ablation_summary([r for r in inp if r["arch"] == a])]
                for a in sorted({r["arch"] for r in inp})}
    curve = abl.corruption_vs_sigma(inp)
    trends = {f"{e}/{o}": abl.sigma_trend([c for c in curve if (c["env"], c["obs"]) == (e, o)])
              for e, o in sorted({(c["env"], c["obs"]) for c in curve})}
    matrix_groups = [g.row() for g in abl.ablation_summary(mat)]
    open_shares = {arm: float(np.median([r["open_share"] for r in inp if r["mask"] == arm]))
                   for arm in abl.MASKS if any(r["mask"] == arm for r in inp)}
    _write_csv(ctx.results_dir / "mask-ablation.csv", groups + [{**g, "gate": "matrix"} for g in matrix_groups])
    figs = []
    if inp:
        figs.append(ablation_figure(ctx.figures_dir / "mask-ablation.png", inp, curve, abl.MASKS,
                                    title=f"{ctx.env}: causal-mask ablation (input gate, {regime} regime)").name)
    if mat:
        figs.append(ablation_figure(ctx.figures_dir / "mask-ablation-matrix.png", mat, abl.corruption_vs_sigma(mat),
                                    abl.MASKS, title=f"{ctx.env}: mask ablation with the matrix gate (ICWM)").name)
    summary = {"env": ctx.env, "groups": groups, "per_eval_set": per_eval, "per_arch": per_arch, "curve": curve,
               "sigma_trend": trends, "matrix_groups": matrix_groups, "open_share": open_shares, "figures": figs,
               "n_runs": len({(r["cell"], r["mask"], r["gate"]) for r in all_rows}) * max(1, ctx.profile.seeds)}
    _write_summary(ctx, "mask-ablation", summary)
    return summary


# ==================================================================== structure
def _structure_rows(ctx) -> list[dict]:
    """One row per (model cell, member, evaluation set): its relative error and the graph error of
    the discovered mask on its training dataset."""
    disc = {}                          # training dataset key -> graph scores of its model_mask discovery
    for sc in ctx.cells("score", algorithm=ctx.profile.model_mask):
        disc[ctx.cell(sc.inputs["discovery"]).inputs["data"]] = ctx.graph_scores(sc)
    out = []
    for ev in ctx.cells("evaluate"):
        m = ctx.cell(ev.inputs["model"])
        s = disc.get(m.inputs["train"])
        if s is None:
            continue
        g = s.get("normalized_spectral", s.get("shd"))
        for r in json.loads((ctx.folder(ev) / "rows.json").read_text()):
            if r.get("member", -1) < 0:
                continue
            out.append({"env": ctx.env, "obs": m.tags["obs"], "regime": m.tags["regime"],
                        "sigma": float(m.tags["sigma"]),
                        "arch": m.tags["model"], "seed": r["seed"], "eval_set": r["eval_set"],
                        "graph_error": _f(g), "graph_shd": _f(s.get("shd")), "ood_error": _f(r["delta_variance"]),
                        "replicate": m.tags.get("replicate", 0)})
    return out


def structure(ctx) -> dict:
    """Graph error vs OOD error: pooled, within cells, the AWM placebo, σ conditioning, matched pairs,
    and the cell-paired ICWM/AWM ratio on every shifted layout."""
    from icwm_mj.viz.ood import structure_figure

    rows = _structure_rows(ctx)
    out: dict[str, Any] = {"env": ctx.env,
                           "n_runs": len({(r["obs"], r["regime"], r["sigma"], r["arch"], r["seed"]) for r in rows})}
    per_eval = {}
    for ev in sorted({r["eval_set"] for r in rows}):
        rs = [r for r in rows if r["eval_set"] == ev]
        cells = st.within_cell_spearman(rs, keys=("env", "obs", "arch"))
        per_eval[ev] = {"pooled": dataclasses.asdict(st.pooled_spearman(rs)),
                        "within_cells": cells,
                        "median_within": float(np.median([c["rho"] for c in cells])) if cells else float("nan"),
                        "placebo": st.placebo_test(cells), "sigma": st.sigma_conditioning(rs)}
    out["per_eval_set"] = per_eval
    adv = [r for r in rows if r["eval_set"] == "adversarial"]
    pairs = st.matched_pairs(adv, pair_keys=("env", "obs", "regime", "sigma", "seed", "eval_set", "replicate"))
    out["matched_pairs"] = {a: dataclasses.asdict(v) for a, v in pairs.items()}
    # the cell-paired ICWM/AWM ratio on the shifted layouts (the stretched-two_door test; Easy Give-Way's control)
    shift_ratios = []
    agents = ctx.profile.agents[0]
    for obs in ctx.profile.obs:
        for sh in _shifts(ctx.env):
            a_all, b_all, per_sigma = [], [], []
            for sigma in sorted(set(ctx.profile.sigmas)):
                mi = ctx.cells("model", model="icwm", obs=obs, sigma=float(sigma),
                               regime=ctx.profile.regimes[0].name, agents=agents)
                ma = ctx.cells("model", model="awm", obs=obs, sigma=float(sigma),
                               regime=ctx.profile.regimes[0].name, agents=agents)
                if not mi or not ma:
                    continue
                ei = _maps_for(ctx, mi[0], sh, flag=False)["model"]
                ea = _maps_for(ctx, ma[0], sh, flag=False)["model"]
                ai = np.concatenate([m_.err for m_ in ei])
                aa = np.concatenate([m_.err for m_ in ea])
                a_all.append(ai)
                b_all.append(aa)
                summ, share = st.cell_paired_ratio(ai, aa)
                per_sigma.append({"sigma": sigma, **dataclasses.asdict(summ), "share_icwm_better": share})
            if a_all:
                summ, share = st.cell_paired_ratio(np.concatenate(a_all), np.concatenate(b_all))
                shift_ratios.append({"obs": obs, "shift": sh, **dataclasses.asdict(summ), "share_icwm_better": share,
                                     "per_sigma": per_sigma})
    out["shift_icwm_over_awm"] = shift_ratios
    ctx.add_rows("structure", [{"obs": r["obs"], "metric": "structure_icwm_over_awm", "value": r["median_ratio"],
                                "n": r["n"], "shift": r["shift"], "wilcoxon_p": r["wilcoxon_p"]} for r in shift_ratios]
                 + [{"eval_set": ev, "metric": "structure_pooled_spearman", "value": v["pooled"]["rho"],
                     "p": v["pooled"]["p_value"], "n": v["pooled"]["n"]} for ev, v in per_eval.items()]
                 + [{"eval_set": ev, "metric": "structure_spearman_given_sigma",
                     "value": v["sigma"]["rho_graph_ood_given_sigma"], "p": v["sigma"]["p_graph_ood_given_sigma"]}
                    for ev, v in per_eval.items()])
    _write_csv(ctx.results_dir / "structure.csv", rows)
    figs = []
    if adv:
        figs.append(structure_figure(ctx.figures_dir / "structure.png", adv, out["matched_pairs"],
                                     title=f"{ctx.env}: structural error vs adversarial error").name)
    out["figures"] = figs
    _write_summary(ctx, "structure", out)
    return out


# ==================================================================== uncertainty
def uncertainty_cell(ctx, model):
    s = _settings(ctx)
    evals = _eval_inputs(ctx, model.tags["obs"], model.tags["agents"])
    ood = "adversarial" if "adversarial" in evals else sorted(evals)[0]
    config = {"n_id": s["n_id"], "n_ood": s["n_ood"], "n_draws": s["n_draws"], "epochs": s["cloud_epochs"],
              "max_fit": s["cloud_max_fit"], "val_fraction": model.config["val_fraction"], "ood_set": ood,
              "version": VERSION}
    inputs = {"model": model.key, "train": model.inputs["train"], "ood": evals[ood]}
    base = _row_base(model)

    def work(folder: Path, config: dict, ins: dict) -> list:
        import torch

        from icwm_mj.models import SpineCloud, TrainConfig, summarize_uncertainty
        from icwm_mj.sweep import stages

        torch.set_num_threads(1)
        net = stages.load_cell_model(ins["model"])
        fit, val = stages.split_train_val(stages.load_cell_dataset(ins["train"]).transitions(), config["val_fraction"])
        fit_c = fit.subset(np.arange(min(fit.n, config["max_fit"])))
        id_set = val.subset(np.arange(min(val.n, config["n_id"])))
        ood_all = stages.load_cell_dataset(ins["ood"]).transitions()
        ood_set = ood_all.subset(np.arange(min(ood_all.n, config["n_ood"])))
        if net.kind == "cvae":
            source = net
        else:
            source = SpineCloud(net, train=TrainConfig(epochs=config["epochs"], patience=5, seed=0, progress=False,
                                                       n_threads=1, device="cpu")).fit(fit_c, val)
        summ = summarize_uncertainty(source, id_set, ood_set, n_draws=config["n_draws"])
        # draws of the first ID and OOD transition, for the scene figure
        scene = {}
        for tag, data in (("id", id_set), ("ood", ood_set)):
            one = data.subset(np.arange(1))
            model = source.spine if hasattr(source, "spine") else source
            draws = source.sample(one.states, one.actions, model.history_for(one), n_draws=config["n_draws"])
            scene[f"{tag}/state"], scene[f"{tag}/next"], scene[f"{tag}/draws"] = (one.states[0], one.next_states[0],
                                                                                  draws[:, 0])
        buf = io.BytesIO()
        np.savez(buf, **scene)
        from icwm_mj.io import atomic_write_bytes
        atomic_write_bytes(folder / "scene.npz", buf.getvalue())
        return [{**base, "metric": "uncertainty_inflation", "dim": d["dim"], "width_id": d["width_id"],
                 "width_ood": d["width_ood"],
                 "value": d["inflation"], "n": int(id_set.n)} for d in summ.rows()]

    rows, folder = _run(ctx, "uncertainty", config, inputs, work, label=f"cloud {model.label}", tags=dict(model.tags))
    return rows, folder


def uncertainty(ctx) -> dict:
    """Spine-and-cloud width per dimension in vs out of distribution, inflation vs σ, sorted profile."""
    from icwm_mj.viz.ood import cloud_scene_figure, uncertainty_figure

    regime = ctx.profile.regimes[0].name
    fits, table, scene_src = [], [], None
    names = None
    for m in _model_cells(ctx, regime=regime, agents=ctx.profile.agents[0]):
        if m.tags["sigma"] not in UNCERTAINTY_SIGMAS:
            continue
        rows, folder = uncertainty_cell(ctx, m)
        table += rows
        # the physical dims: derived outputs (rel.*, lidar, goal offsets) follow from the positions
        keep = [i for i, r in enumerate(rows) if not r["dim"].startswith(("rel.", "agent0.lidar", "agent1.lidar"))
                and ".lidar" not in r["dim"]]
        fits.append(un.Fit(m.tags["model"], float(m.tags["sigma"]), m.tags["obs"], tuple(rows[i]["dim"] for i in keep),
                           np.array([rows[i]["width_id"] for i in keep]),
                           np.array([rows[i]["width_ood"] for i in keep])))
        names = names or ctx.dataset(m).schema.names
        if (m.tags["model"] == "icwm" and m.tags["obs"] == ctx.profile.obs[0]
                and (scene_src is None or m.tags["sigma"] == 0.5)):
            scene_src = (m, folder)
    trend = un.inflation_vs_sigma(fits)
    profile = un.sorted_profile(fits) if fits else {}
    share = un.inflated_share(fits)
    widths = un.width_table(fits)
    per_obs = {obs: un.inflated_share([f for f in fits if f.obs == obs]) for obs in ctx.profile.obs}
    trend_obs = {obs: un.inflation_vs_sigma([f for f in fits if f.obs == obs]) for obs in ctx.profile.obs}
    top = [{"model": f.model, "sigma": f.sigma, "obs": f.obs, "top": un.most_inflated(f, 3)} for f in fits]
    _write_csv(ctx.results_dir / "uncertainty.csv", table)
    figs = []
    if fits:
        figs.append(uncertainty_figure(ctx.figures_dir / "uncertainty.png", fits, trend, profile,
                                       title=f"{ctx.env}: cloud widths in and out of distribution ({regime})").name)
    if scene_src is not None and names is not None:
        m, folder = scene_src
        z = np.load(folder / "scene.npz")
        layout = _base_layout(ctx.env, m.tags["agents"])
        idx = [[names.index(f"agent{i}.x"), names.index(f"agent{i}.y")] for i in range(layout.n_agents)]
        scenes = []
        for tag, color in (("id", "tab:green"), ("ood", "tab:red")):
            st_, nx, dr = z[f"{tag}/state"], z[f"{tag}/next"], z[f"{tag}/draws"]
            scenes.append({"label": f"{'in' if tag == 'id' else 'out of'} distribution: ICWM σ={m.tags['sigma']:g}",
                           "layout": "base", "state": dict(zip(names, map(float, st_))),
                           "draws": np.stack([dr[:, j] for j in idx], axis=1), "truth": np.array([nx[j] for j in idx]),
                           "color": color})
        figs.append(cloud_scene_figure(ctx.figures_dir / "uncertainty-scene.png", {"base": layout}, scenes,
                                       title=f"{ctx.env}: spine + cloud draws of the next positions (+: true)").name)
    summary = {"env": ctx.env, "n_fits": len(fits), "widths": widths, "trend": trend, "share": share,
               "c6": un.c6_test(fits),
               "share_per_obs": per_obs, "trend_per_obs": trend_obs, "top_dims": top, "figures": figs,
               "profile": {k: {kk: np.asarray(vv).tolist() for kk, vv in v.items()} for k, v in profile.items()}}
    _write_summary(ctx, "uncertainty", summary)
    return summary


# ==================================================================== interventions (issue 29)
def _collection_success(ds) -> float:
    """Share of a give_way dataset's episodes in which both agents stood within GOAL_RADIUS of their
    goals at one step (the env's success; NaN for another env): does ζ break the cooperation?"""
    if ds.manifest.get("env") != "give_way":
        return float("nan")
    from icwm_mj.envs import make
    from icwm_mj.envs.give_way import GOAL_RADIUS
    from icwm_mj.scenes.layout import Layout

    goals = make("give_way", layout=Layout.from_dict(ds.manifest["layout"]), batch=1).goals()[0]
    names = list(ds.schema.names)
    cols = [(names.index(f"agent{i}.x"), names.index(f"agent{i}.y")) for i in range(len(goals))]
    ok = []
    for e in range(ds.n_episodes):
        st = ds.episode(e)["states"]
        d = np.stack([np.hypot(st[:, cx] - g[0], st[:, cy] - g[1]) for (cx, cy), g in zip(cols, goals)], axis=1)
        ok.append(bool((d < GOAL_RADIUS).all(axis=1).any()))
    return float(np.mean(ok)) if ok else float("nan")


def interventions(ctx) -> dict:
    """Each collection regime's ζ against the paper's uniform ζ at the same budget, paired by dataset
    (obs, agents, σ, replicate, model): adversarial / biased-optimal / random Δ_variance beside the
    persistence and linear ratios, the PCMCI+ graph error, the adversarial coverage, and the expert's
    task success while collecting; two-sided Wilcoxon signed-rank on log ratios over the pairs."""
    from icwm_mj.sweep.results import Results, build_rows, to_table
    from icwm_mj.sweep.stats import dataset_units, paired_wilcoxon

    regimes = {r.name: r for r in ctx.profile.regimes}
    ref = next((n for n, r in regimes.items() if r.intervention == "uniform"), None)
    if ref is None or len(regimes) < 2:       # nothing to compare (e.g. paper-normal): no section
        print("[analysis interventions] not applicable: the profile has no uniform-ζ regime beside another")
        return {}
    res = Results.from_table(to_table(build_rows(ctx.plan, ctx.store)))
    pair_keys = ("obs", "agents", "sigma", "replicate", "model")
    table, rows = [], []
    for es in ctx.profile.eval_sets:
        units = dataset_units(res, eval_set=es)
        by = {(u["regime"],) + tuple(u[k] for k in pair_keys): u for u in units}
        for name in [n for n in regimes if n != ref]:
            for model in sorted({u["model"] for u in units}):
                pairs = [(u, by.get((ref,) + k[1:])) for k, u in by.items() if k[0] == name and u["model"] == model]
                pairs = [(a, b) for a, b in pairs if b is not None]
                t = paired_wilcoxon([a["value"] for a, _ in pairs], [b["value"] for _, b in pairs])
                row = {"eval_set": es, "regime": name, "model": model, "quantity": "delta_variance",
                       "ratio": t.ratio, "p": t.p, "n": t.n,
                       "ours_vs_persistence": float(np.nanmedian([a["ratio"] for a, _ in pairs])) if pairs else None,
                       "uniform_vs_persistence": float(np.nanmedian([b["ratio"] for _, b in pairs])) if pairs else None,
                       "linear_vs_persistence": float(np.nanmedian([a["linear_ratio"] for a, _ in pairs]))
                       if pairs else None}
                table.append(row)
                for sg in sorted({a["sigma"] for a, _ in pairs}):      # where it is in reach, σ by σ
                    g = [(a, b) for a, b in pairs if a["sigma"] == sg]
                    tg = paired_wilcoxon([a["value"] for a, _ in g], [b["value"] for _, b in g])
                    mine = float(np.nanmedian([a["ratio"] for a, _ in g]))
                    theirs = float(np.nanmedian([b["ratio"] for _, b in g]))
                    lin = float(np.nanmedian([a["linear_ratio"] for a, _ in g]))
                    table.append({"eval_set": es, "regime": name, "model": model, "quantity": "by_sigma",
                                  "sigma": sg, "ratio": tg.ratio, "p": tg.p, "n": tg.n,
                                  "lower_in": int(sum(a["value"] < b["value"] for a, b in g)),
                                  "ours_vs_persistence": mine, "uniform_vs_persistence": theirs,
                                  "linear_vs_persistence": lin, "in_reach": bool(max(mine, theirs) < min(1.0, lin))})
    # per dataset: graph error, adversarial coverage, collection success
    data = {}
    for c in ctx.cells("dataset", kind="train"):
        tg = c.tags
        data[(tg["regime"], tg["obs"], tg["agents"], tg["sigma"], tg["replicate"])] = {"cell": c}
    disc = res.where(row_kind="discovery", metric="normalized_spectral", mask=ctx.profile.model_mask)
    for i in range(len(disc)):
        k = (disc["regime"][i], disc["obs"][i], disc["agents"][i], disc["sigma"][i], disc["replicate"][i])
        if k in data:
            data[k]["graph_error"] = float(disc["value"][i])
    cov = res.where(row_kind="coverage", metric="nn_distance_median", eval_set="adversarial")
    for i in range(len(cov)):
        k = (cov["regime"][i], cov["obs"][i], cov["agents"][i], cov["sigma"][i], cov["replicate"][i])
        if k in data:
            data[k]["coverage"] = float(cov["value"][i])
    for k, d in data.items():
        d["success"] = _collection_success(ctx.dataset(d.pop("cell")))
        rows.append({"regime": k[0], "obs": k[1], "agents": k[2], "sigma": k[3], "replicate": k[4],
                     "metric": "intervention_dataset", "value": d.get("graph_error"),
                     "coverage": d.get("coverage"), "success": d["success"]})
    for name in [n for n in regimes if n != ref]:
        for q in ("graph_error", "coverage", "success"):
            pairs = [(d[q], data[(ref,) + k[1:]][q]) for k, d in data.items()
                     if k[0] == name and (ref,) + k[1:] in data and q in d and q in data[(ref,) + k[1:]]]
            if q == "success":          # shares can be 0: compare them as they are
                a, b = np.asarray([x for x, _ in pairs], float), np.asarray([y for _, y in pairs], float)
                ok = np.isfinite(a) & np.isfinite(b)
                from scipy import stats as sps

                diff = a[ok] - b[ok]
                p = float(sps.wilcoxon(diff).pvalue) if ok.sum() >= 5 and np.any(diff != 0) else float("nan")
                table.append({"eval_set": "train", "regime": name, "model": "-", "quantity": "success",
                              "ratio": float(np.mean(a[ok]) / np.mean(b[ok])) if ok.any() and np.mean(b[ok]) > 0
                              else float("nan"), "p": p, "n": int(ok.sum()),
                              "ours": float(np.mean(a[ok])) if ok.any() else None,
                              "uniform": float(np.mean(b[ok])) if ok.any() else None})
                continue
            t = paired_wilcoxon([x for x, _ in pairs], [y for _, y in pairs])
            table.append({"eval_set": "adversarial" if q == "coverage" else "train", "regime": name, "model": "-",
                          "quantity": q, "ratio": t.ratio, "p": t.p, "n": t.n,
                          "ours": float(np.median([x for x, _ in pairs])) if pairs else None,
                          "uniform": float(np.median([y for _, y in pairs])) if pairs else None})
    ctx.add_rows("interventions", rows)
    _write_csv(ctx.results_dir / "interventions.csv", table)
    summary = {"env": ctx.env, "profile": ctx.profile.name, "reference": ref,
               "regimes": {n: {"intervention": r.intervention, "steps": r.intervention_steps}
                           for n, r in regimes.items()}, "table": table}
    _write_summary(ctx, "interventions", summary)
    return summary


def _section_interventions(ctx, s: dict) -> str:
    ref, regs = s["reference"], s["regimes"]
    t = s["table"]
    lines = [f"Each regime's random-action process ζ against the paper's uniform ζ (`{ref}`), same transitions per "
             "dataset, paired by (σ, replicate, model); unit: one training dataset. Ratio = median of ours / "
             "uniform over the pairs (< 1: lower with ours), p: two-sided Wilcoxon signed-rank on the log ratios "
             "(success: on the differences), n pairs. Regimes: " + ", ".join(
                 f"`{n}` = {r['intervention']}" + (f" ({r['steps']:g} steps)" if r["intervention"] != "uniform" else "")
                 for n, r in regs.items()) + ".", "",
             "| quantity | set | regime | model | ours / uniform | p | n | ours vs persistence | uniform vs "
             "persistence | linear vs persistence |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in t:
        if r["quantity"] != "delta_variance":
            continue
        lines.append(f"| Δ_variance | {r['eval_set']} | {r['regime']} | {r['model']} | {fmt(r['ratio'])} | "
                     f"{fmt(r['p'])} | {r['n']} | {fmt(r.get('ours_vs_persistence'))} | "
                     f"{fmt(r.get('uniform_vs_persistence'))} | {fmt(r.get('linear_vs_persistence'))} |")
    by = [r for r in t if r["quantity"] == "by_sigma" and r["eval_set"] == "adversarial"]
    if by:
        lines += ["", "Adversarial Δ_variance σ by σ (in reach: both ζ's models beat persistence and the linear fit "
                  "there; 5 pairs cannot reach p < 0.05 in a two-sided signed-rank test, so the count of pairs "
                  "where ours is lower is given beside):", "",
                  "| regime | model | σ | ours / uniform | lower in | ours vs persistence | uniform vs persistence | "
                  "linear vs persistence | in reach |", "|---|---|---|---|---|---|---|---|---|"]
        for r in by:
            lines.append(f"| {r['regime']} | {r['model']} | {r['sigma']:g} | {fmt(r['ratio'])} | {r['lower_in']} of "
                         f"{r['n']} | {fmt(r['ours_vs_persistence'])} | {fmt(r['uniform_vs_persistence'])} | "
                         f"{fmt(r['linear_vs_persistence'])} | {'yes' if r['in_reach'] else 'no'} |")
    lines += ["", "| per dataset | regime | ours (median; success: mean) | uniform | ours / uniform | p | n |",
              "|---|---|---|---|---|---|---|"]
    label = {"graph_error": "PCMCI+ graph error (normalized spectral)",
             "coverage": "adversarial coverage: median NN distance (sd units)",
             "success": "expert's task success while collecting"}
    for r in t:
        if r["quantity"] in label:
            lines.append(f"| {label[r['quantity']]} | {r['regime']} | {fmt(r.get('ours'))} | {fmt(r.get('uniform'))} | "
                         f"{fmt(r['ratio'])} | {fmt(r['p'])} | {r['n']} |")
    # the plain reading: where a persistent ζ lowered the adversarial error significantly, in reach
    found = []
    for r in t:
        if r["quantity"] == "delta_variance" and r["eval_set"] == "adversarial" and np.isfinite(_f(r["p"])):
            inreach = _f(r.get("ours_vs_persistence")) < 1 and _f(r.get("ours_vs_persistence")) < _f(
                r.get("linear_vs_persistence"))
            if r["p"] < 0.05:
                found.append(f"{r['regime']} {r['model']}: {fmt(r['ratio'])}× uniform's adversarial Δ_variance "
                             f"(p = {fmt(r['p'])}, n = {r['n']}; "
                             + ("beats persistence and the linear fit" if inreach else
                                "still loses to persistence or the linear fit: not a finding about the physics")
                             + ")")
    reach = [f"{r['regime']} {r['model']} at σ = {r['sigma']:g}: {fmt(r['ratio'])}× ({r['lower_in']} of {r['n']} "
             "pairs lower)" for r in by if r["in_reach"]]
    lines += ["", "**Reading.** " + ("; ".join(found) + "." if found else
                                     "No persistent ζ changed the adversarial Δ_variance significantly (p < 0.05).")
              + (" Where the models are in reach: " + "; ".join(reach) + "." if reach else
                 " At no σ are both ζ's models in reach of persistence and the linear fit.")]
    return "\n".join(lines)


ANALYSES: dict[str, Callable[[Any], dict]] = {
    "error-density": error_density,
    "layout-shift": layout_shift,
    "mask-ablation": mask_ablation,
    "structure": structure,
    "uncertainty": uncertainty,
    "interventions": interventions,
}



# ==================================================================== report
PAPER_ED_GIVE_WAY = {   # tab:ed-all, give_way: (obs, regime) -> model -> sigma -> (e, r_z)
    ("full", "normal"): {"icwm": {0.99: (28.37, 48.96), 0.5: (13.55, 0.06), 0.01: (19.93, 0.29)},
                         "ricwm": {0.99: (93.88, 1.57), 0.5: (8.88, 1.79), 0.01: (26.56, 0.79)},
                         "awm": {0.99: (32.77, 81.97), 0.5: (10.06, 0.18), 0.01: (21.09, 0.19)},
                         "cvae": {0.99: (17.16, 2.46), 0.5: (11.73, 1.09), 0.01: (29.24, 0.91)}},
    ("full", "high"): {"icwm": {0.99: (60.66, 29.16), 0.5: (21.40, 0.36), 0.01: (22.20, 0.24)},
                       "ricwm": {0.99: (79.88, 1.56), 0.5: (8.08, 2.21), 0.01: (24.12, 0.80)},
                       "awm": {0.99: (56.98, 22.21), 0.5: (11.30, 0.66), 0.01: (18.77, 0.16)},
                       "cvae": {0.99: (7.89, 24.19), 0.5: (11.12, 1.47), 0.01: (28.61, 0.98)}},
    ("noisy", "normal"): {"icwm": {0.99: (9.28, 0.87), 0.5: (10.50, 0.07), 0.01: (19.59, 0.67)},
                          "ricwm": {0.99: (66.37, 1.31), 0.5: (10.41, 1.03), 0.01: (20.12, 0.80)},
                          "awm": {0.99: (9.09, 0.77), 0.5: (10.89, 0.10), 0.01: (20.34, 0.97)},
                          "cvae": {0.99: (24.13, 0.88), 0.5: (11.75, 1.71), 0.01: (22.41, 0.88)}},
    ("noisy", "high"): {"icwm": {0.99: (7.67, 1.74), 0.5: (11.03, 0.34), 0.01: (22.61, 0.74)},
                        "ricwm": {0.99: (77.58, 1.21), 0.5: (11.56, 0.89), 0.01: (20.90, 0.75)},
                        "awm": {0.99: (7.86, 2.17), 0.5: (10.99, 0.20), 0.01: (19.95, 0.65)},
                        "cvae": {0.99: (17.89, 1.27), 0.5: (11.49, 1.74), 0.01: (22.92, 0.88)}},
}
PAPER_SHIFT_GIVE_WAY = {   # tab:shift-all at interv. 0.01: (shift, obs, regime) -> model -> (rho_dyn, rho_pos)
    ("mirror", "full", "normal"): {"icwm": (1.1, 1.0), "ricwm": (1.0, 1.0), "awm": (1.1, 1.0), "cvae": (1.0, 1.0)},
    ("mirror", "full", "high"): {"icwm": (1.2, 0.9), "ricwm": (0.9, 0.8), "awm": (1.3, 1.2), "cvae": (1.0, 1.0)},
    ("mirror", "noisy", "normal"): {"icwm": (1.0, 1.0), "ricwm": (1.0, 1.0), "awm": (1.0, 1.0), "cvae": (1.0, 1.0)},
    ("mirror", "noisy", "high"): {"icwm": (1.1, 1.3), "ricwm": (1.0, 1.0), "awm": (1.0, 0.7), "cvae": (1.0, 1.0)},
    ("easy", "full", "normal"): {"icwm": (0.2, 3.1), "ricwm": (0.3, 4.6), "awm": (0.2, 2.4), "cvae": (0.4, 2.7)},
    ("easy", "full", "high"): {"icwm": (0.2, 3.4), "ricwm": (0.3, 4.9), "awm": (0.7, 2.1), "cvae": (0.4, 2.9)},
    ("easy", "noisy", "normal"): {"icwm": (0.3, 2.9), "ricwm": (0.3, 2.9), "awm": (0.3, 2.9), "cvae": (0.4, 2.6)},
    ("easy", "noisy", "high"): {"icwm": (0.4, 2.7), "ricwm": (0.3, 2.9), "awm": (0.3, 2.9), "cvae": (0.4, 2.6)},
}
PAPER_SHIFT_RANGES = {   # the paper's stated ranges at interv. 0.01 (Discussion of tab:shift-all)
    ("give_way", "mirror"): {"rho_dyn": (0.9, 1.3), "rho_pos": (0.7, 1.3)},
    ("give_way", "easy"): {"rho_dyn": (0.0, 0.7), "rho_pos": (2.1, 4.9)},
    ("two_door", "wrapped"): {"rho_dyn": (1.0, 1.1), "rho_pos": (1.1, 1.2)},
    ("two_door", "anti_causal"): {"rho_dyn": (2.4, 6.4), "rho_pos": (0.3, 1.7)},
    ("two_door", "rotated"): {"rho_dyn": (1.4, 3.6), "rho_pos": (1.4, 5.6)},
    ("two_door", "mirror"): {"rho_dyn": (0.6, 4.2), "rho_pos": (1.0, 3.0)},
    ("two_door", "stretched"): {"rho_dyn": (0.9, 2.4), "rho_pos": (1.7, 3.1)},
}


def _load(ctx, name: str) -> dict | None:
    p = ctx.results_dir / f"{name}.json"
    return json.loads(p.read_text()) if p.exists() else None


def _verdict(ok: bool | None) -> str:
    return {True: "**agree**", False: "**disagree**", None: "**inconclusive**"}[ok]


def _figure_lines(figures: list[str], captions: dict[str, str] | str) -> list[str]:
    """Markdown for each figure file: the image, then its caption line (``captions`` by file name, or one
    caption for every figure)."""
    lines: list[str] = []
    for f in figures:
        cap = captions.get(f, "") if isinstance(captions, dict) else captions
        lines += ["", f"![{f}](figures/{f})", "", f"*Figure ({f}): {cap}*"]
    return lines


def _in(v: float, lo: float, hi: float, slack: float = 0.0) -> bool | None:
    if not math.isfinite(v):
        return None
    return lo * (1 - slack) <= v <= hi * (1 + slack)


def _md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)


def _identical_models(table: Sequence[dict], a: str, b: str) -> list[float]:
    """σ values at which models a and b have the same error in every condition (to 1e-9)."""
    out = []
    for sigma in sorted({r["sigma"] for r in table}):
        ra = {(r["obs"], r["regime"]): _f(r["model_err"]) for r in table if r["model"] == a and r["sigma"] == sigma}
        rb = {(r["obs"], r["regime"]): _f(r["model_err"]) for r in table if r["model"] == b and r["sigma"] == sigma}
        if ra and ra.keys() == rb.keys() and all(abs(ra[k] - rb[k]) <= 1e-9 * max(abs(ra[k]), 1e-300) for k in ra):
            out.append(sigma)
    return out


def _section_error_density(ctx, s: dict) -> str:
    t = s["table"]
    conds = list(dict.fromkeys((r["obs"], r["regime"]) for r in t))
    lines = [f"Per-cell error err (Eq. err-dyn, dynamic dims, each divided by its training std) of the frozen "
             f"models on the grid probes ({s['settings']['per_cell'] or 100} transitions per cell, both pinned-agent "
             f"datasets averaged), the zone ratio r_z (interaction zone vs all other cells; p: one-sided Mann-Whitney "
             f"against a size-matched pool, the larger of the two datasets' p), and the share of cells whose predicted "
             f"next-state distribution differs from the simulator's (MMD permutation tests, BH q = 0.05). Persistence "
             f"(ŝ' = s) and the linear fit on the same probes stand beside every model.", ""]
    header = ["model", "σ"]
    for o, r in conds:
        header += [f"{o}/{r} e", "r_z (p)", "flagged", "persist. e / r_z", "linear e / r_z"]
    paper = PAPER_ED_GIVE_WAY if ctx.env == "give_way" else {}
    if paper:
        header += [f"paper {o}/{r} e / r" for o, r in conds]
    body = []
    keys = list(dict.fromkeys((r["model"], r["sigma"]) for r in t))
    for model, sigma in sorted(keys, key=lambda k: (MODEL_ORDER.index(k[0]) if k[0] in MODEL_ORDER else 9, -k[1])):
        row = [NAMES.get(model, model), f"{sigma:g}"]
        for o, rg in conds:
            r = next((x for x in t if (x["model"], x["sigma"], x["obs"], x["regime"]) == (model, sigma, o, rg)), None)
            if r is None:
                row += ["–"] * 5
                continue
            rz = fmt(r["model_r_z"], 2)
            row += [fmt(r["model_err"]), f"{'**' + rz + '**' if _f(r['model_r_z']) > 1 else rz} "
                                          f"({fmt(r['model_p_zone'], 2)})",
                    fmt(r.get("model_flagged_share"), 2), f"{fmt(r['persistence_err'])} / "
                                                           f"{fmt(r['persistence_r_z'], 2)}",
                    f"{fmt(r['linear_err'])} / {fmt(r['linear_r_z'], 2)}"]
        if paper:
            for o, rg in conds:
                v = paper.get((o, rg), {}).get(model, {}).get(sigma)
                row.append(f"{v[0]} / {v[1]}" if v else "–")
        body.append(row)
    lines.append(_md_table(header, body))
    lines.append("")
    # claims
    claims = []
    def get(model, sigma, obs="full", regime=None):
        regime = regime or ctx.profile.regimes[0].name
        return next((x for x in t if (x["model"], x["sigma"], x["obs"], x["regime"]) == (model, sigma, obs, regime)),
                    None)
    if ctx.env == "give_way":
        for model in ("icwm", "awm"):
            hi, lo = get(model, 0.99), get(model, 0.01)
            if hi and lo:
                big = None if _f(hi["model_p_zone"]) > 0.05 else _f(hi["model_r_z"]) > 1
                small = _f(lo["model_r_z"]) < 1
                claims.append(f"- Paper: {NAMES[model]} (full, N) carries a large bay ratio at σ = 0.99 "
                              f"({PAPER_ED_GIVE_WAY[('full', 'normal')][model][0.99][1]}) that falls below 1 at σ = "
                              f"0.01 ({PAPER_ED_GIVE_WAY[('full', 'normal')][model][0.01][1]}). Ours: r_z = "
                              f"{fmt(hi['model_r_z'], 3)} (p = {fmt(hi['model_p_zone'], 2)}) at 0.99: "
                              f"{_verdict(big)}; {fmt(lo['model_r_z'], 3)} (p = {fmt(lo['model_p_zone'], 2)}) at "
                              f"0.01: {_verdict(small)}.")
        c, i = get("cvae", 0.99), get("icwm", 0.99)
        if c and i:
            ok = _f(c["model_r_z"]) < _f(i["model_r_z"])
            claims.append("- Paper: C-VAE's map is much flatter than the causal models' at σ = 0.99 (bay ratio 2.46 "
                          f"vs ICWM 48.96). Ours: C-VAE r_z = {fmt(c['model_r_z'], 3)} vs ICWM "
                          f"{fmt(i['model_r_z'], 3)}: {_verdict(ok)}.")
        levels = []
        for sigma in (0.99, 0.5, 0.01):
            r = get("icwm", sigma)
            pv = PAPER_ED_GIVE_WAY[("full", "normal")]["icwm"][sigma][0]
            if r:
                ok = 1 / 3 <= _f(r["model_err"]) / pv <= 3
                levels.append(f"σ = {sigma:g}: ours {fmt(r['model_err'])} vs paper {pv} ({_verdict(ok)}, within 3x; "
                              f"persistence {fmt(r['persistence_err'])}, linear {fmt(r['linear_err'])})")
        if levels:
            claims.append("- Global error level, ICWM full/N (Eq. err-dyn normalized by the training targets' std, so "
                          "it compares within an env only): " + "; ".join(levels) + ".")
    if ctx.env == "navigation":
        above = [r for r in t if _f(r["model_r_z"]) > 1]
        claims.append(f"- Paper: in navigation r_z > 1 for every model (the lidar disc). Ours: {len(above)} of "
                      f"{len(t)} rows above 1: {_verdict(len(above) == len(t))}.")
    same = _identical_models(t, "icwm", "awm")
    if same:
        claims.append(f"- ICWM and AWM give identical errors at σ = {', '.join(f'{x:g}' for x in same)}: the "
                      "discovered PCMCI+ input gate is open (= 1) on every input there (each input drives some "
                      "output), so ICWM is AWM with the same seeds. The paper's caveat (an input gate cannot express "
                      "input-by-output sparsity; give_way keeps 94% open) is total here; the matrix-gate ablation is "
                      "the informative one.")
    claims.append("- The paper's text reads its intervention level both ways (\"a high intervention level means the "
                  "data is more exploratory\", then \"lowering the intervention level from 0.99 to 0.01 ... "
                  "exploratory data is what teaches the model the interaction region\"); we compare by the printed σ "
                  "label, which reference/paper-notes.md takes as the random-action probability.")
    lines += claims
    figures = s.get("figures") or ([s["figure"]] if s.get("figure") else [])
    if figures:
        lines += [""] + [f"![error density](figures/{f})" for f in figures] + [
                  "", f"*Figures (error-density-MODEL.png, one page per model): per-cell err over the {ctx.env} "
                  "geometry (walls grey, doors coloured), rows σ, columns observation / regime, one log colour scale "
                  "across the pages; magenta squares: the "
                  "pinned agent of each averaged dataset; dashed cyan: the a-priori interaction zone; gold dots: cells "
                  "flagged by the BH-corrected MMD tests; labels: global err and r_z, persistence's err beside.*"]
    return "\n".join(lines)


def _section_layout_shift(ctx, s: dict) -> str:
    ratios = s["ratios"]
    lines = ["The frozen models on every shifted layout with the same grid protocol; ρ = mean err on the shifted "
             "layout over the same model's mean err on the source layout (dataset-averaged), ρ_dyn on the dynamic "
             "dims, ρ_pos on the swept agent's position; persistence's ρ_dyn beside. The paper's table is at σ = "
             "0.01.", ""]
    sig = min((r["sigma"] for r in ratios if r["sigma"] > 0), default=None)
    header = ["shift", "obs", "regime", "model", "ρ_dyn", "ρ_pos", "persist. ρ_dyn", "linear ρ_dyn",
              "paper ρ_dyn / ρ_pos"]
    body = []
    for r in ratios:
        if r["sigma"] != sig:
            continue
        pv = (PAPER_SHIFT_GIVE_WAY.get((r["shift"], r["obs"], r["regime"]), {}).get(r["model"])
              if ctx.env == "give_way" else None)
        body.append([r["shift"], r["obs"], r["regime"], NAMES.get(r["model"], r["model"]), fmt(r["rho_dyn"], 2),
                     fmt(r["rho_pos"], 2), fmt(r["persistence_rho_dyn"], 2), fmt(r["linear_rho_dyn"], 2),
                     f"{pv[0]} / {pv[1]}" if pv else "–"])
    lines += [f"At σ = {sig:g}:" if sig is not None else "", "", _md_table(header, body), ""]
    for sh in s["shifts"]:
        rng = PAPER_SHIFT_RANGES.get((ctx.env, sh))
        sel = [r for r in ratios
               if r["shift"] == sh and r["sigma"] == sig and r["model"] in ("icwm", "ricwm", "awm", "cvae")]
        if not rng or not sel:
            continue
        md, mp = float(np.median([r["rho_dyn"] for r in sel])), float(np.median([r["rho_pos"] for r in sel]))
        ok_d, ok_p = _in(md, *rng["rho_dyn"]), _in(mp, *rng["rho_pos"])
        lines.append(f"- {sh}: paper ρ_dyn in {rng['rho_dyn']}, ρ_pos in {rng['rho_pos']}; ours (median over models, "
                     f"obs, regimes at σ = {sig:g}) ρ_dyn = {fmt(md, 2)} ({_verdict(ok_d)}), ρ_pos = {fmt(mp, 2)} "
                     f"({_verdict(ok_p)}).")
    nov = [n for n in s["novel"] if n["n_novel"] > 0]
    if nov:
        lines += ["", "Novel cells (reachable only on the shifted layout): median err there over the shared-cell "
                      "median.", ""]
        body = [[n["shift"], n["obs"], n["regime"], NAMES.get(n["model"], n["model"]), f"{n['sigma']:g}", n["n_novel"],
                 fmt(n["median_novel"]), fmt(n["median_shared"]), fmt(n["ratio"], 3), fmt(n["share_above_5x"], 2)]
                for n in nov if n["model"] in ("icwm", "awm", "ricwm", "cvae")]
        lines += [_md_table(["shift", "obs", "regime", "model", "σ", "novel cells (both datasets)", "median novel",
                             "median shared", "ratio", "share > 5x"], body), ""]
        if ctx.env == "give_way":
            def ratio(model, sigma, obs="full"):
                x = [n["ratio"] for n in nov
                     if (n["shift"], n["model"], n["sigma"], n["obs"]) == ("easy", model, sigma, obs)]
                return x[0] if x else float("nan")
            a01, i01, a05, i05 = ratio("awm", 0.01), ratio("icwm", 0.01), ratio("awm", 0.5), ratio("icwm", 0.5)
            ok = (None if not (math.isfinite(a01) and math.isfinite(a05))
                  else (a01 > 5 and i01 > 5 and a01 > a05 and i01 > i05))
            lines.append(f"- Paper (Easy, full): novel/shared = 75x (AWM), 36x (ICWM) at σ = 0.01, about 1x at 0.5; "
                         f"96 novel cells per dataset. Ours: AWM {fmt(a01, 3)}x, ICWM {fmt(i01, 3)}x at 0.01; "
                         f"{fmt(a05, 3)}x, {fmt(i05, 3)}x at 0.5; {nov[0]['n_novel'] // 2} novel cells per dataset "
                         f"(our widened bay is reachable over its whole width): {_verdict(ok)}.")
    if s.get("velocity"):
        v = s["velocity"]
        lines += ["", "Velocity channel: median log10 err_vel of R-ICWM minus ICWM per region (below 0: R-ICWM better) "
                  "against the region's median training speed.", ""]
        body = [[x["layout"], f"{x['sigma']:g}", x["region"], fmt(x["speed"], 3), fmt(x["delta_log10"], 2)]
                for x in v]
        lines += [_md_table(["layout", "σ", "region", "training speed (m/s)", "Δlog10 R-ICWM − ICWM"], body), ""]
        notch = [x for x in v
                 if x["region"] == "notch" and x["layout"] == "source" and math.isfinite(_f(x["delta_log10"]))]
        wall = [x for x in v
                if x["region"] == "wall" and x["layout"] == "source" and math.isfinite(_f(x["delta_log10"]))]
        if notch and wall:
            nm, wm = (float(np.median([x["delta_log10"] for x in notch])),
                      float(np.median([x["delta_log10"] for x in wall])))
            lines.append("- Paper: R-ICWM's edge grows as the training speed drops (Wall −0.11..+0.34, Notch −0.55 at "
                         f"σ = 0.5, −1.26 at 0.99). Ours (source layout, median over σ): Wall {fmt(wm, 2)}, Notch "
                         f"{fmt(nm, 2)}: {_verdict(nm < wm and nm < 0)}.")
    captions = {"layout-shift-delta.png": "Δ(x, y) = err_shifted − err_source per cell over each shifted layout's "
                                          "geometry (symmetric-log diverging scale); hatched: cells with no source "
                                          "counterpart, coloured by their raw error; labels: ρ_dyn, ρ_pos and the "
                                          "novel/shared ratio.",
                "layout-shift-regions.png": "give_way's regions drawn on the geometry (wall grey, connector gold, "
                                            "notch red) above the per-region medians of every model: raw err on the "
                                            "source, |Δ| on shared cells and raw err on novel cells for the shifts.",
                "layout-shift-velocity.png": "R-ICWM − ICWM in log10 velocity-only error per region against the "
                                             "region's median training speed, one panel per layout; marker: "
                                             "σ."}
    lines += _figure_lines(s.get("figures", []), captions)
    return "\n".join(lines)


def _section_mask_ablation(ctx, s: dict) -> str:
    lines = [f"ICWM and R-ICWM retrained on the same data, config and seeds under four masks ({s['n_runs']} runs: "
             "ground truth, the sweep's discovered PCMCI+ mask, corrupted = discovered with 30% of gates softened to "
             "20% and 30% flipped, dense = all-ones); relative error MSE / Var on the evaluation sets, pairs matched "
             "on (architecture, σ, replicate, seed): one pair per model configuration and training dataset, its "
             "evaluation sets averaged geometrically (the sets of one trained model are not independent units). "
             "Wilcoxon: two-sided paired; CIs: bootstrap of the median.", ""]
    header = ["group", "pairs", "GT", "discovered", "corrupted", "dense", "corrupted / discovered (95% CI)",
              "p (corr. vs disc.)", "added error (95% CI)", "p (GT vs disc.)", "GT / disc.", "p (corr. vs dense)",
              "GT ≤ disc ≤ corr"]
    body = []
    for gset, tag in ((s["groups"], "input"), (s.get("matrix_groups", []), "matrix gate")):
        for g in gset:
            body.append([f"{g['env']}/{g['obs']} ({tag})", g["n_pairs"], fmt(g["median_ground_truth"]),
                         fmt(g["median_discovered"]), fmt(g["median_corrupted"]), fmt(g["median_dense"]),
                         f"{fmt(g['corruption_cost'], 3)} ({fmt(g['cost_ci_low'], 3)}–{fmt(g['cost_ci_high'], 3)})",
                         fmt(g["p_corrupted_vs_discovered"], 2),
                         f"{fmt(g['added_error'])} ({fmt(g['added_ci_low'])}–{fmt(g['added_ci_high'])})",
                         fmt(g["p_gt_vs_discovered"], 2), fmt(g["gt_over_discovered"], 3),
                         fmt(g["p_corrupted_vs_dense"], 2), "yes" if g["ordering_holds"] else "no"])
    lines += [_md_table(header, body), ""]
    for g in s["groups"]:
        cost, p = _f(g["corruption_cost"]), _f(g["p_corrupted_vs_discovered"])
        direction = None if p > 0.05 else (cost > 1)
        size = _in(cost, 1.14, 1.48)
        lines.append(f"- {g['env']}/{g['obs']}: paper: corruption costs 1.14–1.48x in five groups (p ≤ 3e-4), "
                     f"give_way/full marginal (p = 0.10). Ours: {fmt(cost, 3)}x (95% CI {fmt(g['cost_ci_low'], 3)}–"
                     f"{fmt(g['cost_ci_high'], 3)}), p = {fmt(p, 2)}: direction {_verdict(direction)}, size "
                     f"{_verdict(size)}.")
        lines.append(f"  Ordering GT ≤ discovered ≤ corrupted: {_verdict(bool(g['ordering_holds']))} "
                     f"(medians {fmt(g['median_ground_truth'])} / {fmt(g['median_discovered'])} / "
                     f"{fmt(g['median_corrupted'])}); corrupted worse than dense (paper: every group): "
                     f"""{_verdict(None if _f(g['p_corrupted_vs_dense']) > 0.05
                                   else _f(g['median_corrupted']) > _f(g['median_dense']))} """
                     f"(dense {fmt(g['median_dense'])}, p = {fmt(g['p_corrupted_vs_dense'], 2)}).")
        if ctx.env == "give_way":
            lines.append(f"  Paper: in give_way ground truth matches discovered. Ours GT / discovered = "
                         f"{fmt(g['gt_over_discovered'], 3)} (p = {fmt(g['p_gt_vs_discovered'], 2)}): "
                         f"""{_verdict(_f(g['p_gt_vs_discovered']) > 0.05
                                       or abs(_f(g['gt_over_discovered']) - 1) < 0.1)}.""")
    if s.get("open_share"):
        os_ = s["open_share"]
        lines.append("- Share of open input gates (≥ 0.5): " + ", ".join(f"{k} {fmt(v, 2)}" for k, v in os_.items())
                     + " (paper: PCMCI keeps 94% of give_way's inputs open).")
    for k, (rho, p) in s.get("sigma_trend", {}).items():
        lines.append(f"- Corruption cost vs σ ({k}): Spearman ρ = {fmt(rho, 2)} (p = {fmt(p, 2)}); paper: rises with "
                     "σ in five of six groups: "
                     f"{_verdict(None if not math.isfinite(_f(p)) or _f(p) > 0.05 else _f(rho) > 0)}.")
    mg = {g["obs"]: g for g in s.get("matrix_groups", [])}
    ig = {g["obs"]: g for g in s["groups"]}
    for obs, g in mg.items():
        if obs in ig:
            lines.append(f"- Matrix gate ({obs}): ordering GT ≤ disc ≤ corr "
                         f"{'holds' if g['ordering_holds'] else 'does not hold'} (input gate: "
                         f"{'holds' if ig[obs]['ordering_holds'] else 'does not hold'}); corruption cost "
                         f"{fmt(g['corruption_cost'], 3)}x vs {fmt(ig[obs]['corruption_cost'], 3)}x with the input "
                         "gate.")
    lines += _figure_lines(s.get("figures", []),
                           "(a) each mask's relative error over the discovered mask's on the same (obs, architecture, "
                           "σ, seed, evaluation set), boxes per architecture, log scale (1 = discovered); (b) the "
                           "paired corrupted / discovered ratio against training σ, median and IQR.")
    return "\n".join(lines)


def _section_structure(ctx, s: dict) -> str:
    lines = [f"{s['n_runs']} world-model runs (members) joined to the normalized spectral distance of the PCMCI+ mask "
             "discovered on their training dataset (AWM, which gets no graph, joined to the same graph: the placebo). "
             "The within-cell correlation here is taken over (env, obs, arch) cells across σ and regimes, and "
             "conditioning on σ is the partial Spearman correlation given σ. This analysis reads the models it is "
             "given (see Coverage above); the dataset-level test over independent replicates within a σ cell is "
             "claim C5 of the report.", ""]
    header = ["eval set", "pooled ρ (p)", "median within-cell ρ", "graph models / AWM within-cell ρ (MW p)",
              "ρ(σ, graph err)", "ρ(σ, OOD err)", "ρ(graph, OOD | σ) (p)"]
    body = []
    for ev, v in s["per_eval_set"].items():
        pl, sg = v["placebo"], v["sigma"]
        body.append([ev, f"{fmt(v['pooled']['rho'], 2)} ({fmt(v['pooled']['p_value'], 2)})",
                     fmt(v["median_within"], 2),
                     f"{fmt(pl['median_rho_graph'], 2)} / {fmt(pl['median_rho_awm'], 2)} "
                     f"({fmt(pl['p_mannwhitney'], 2)})",
                     fmt(sg["rho_sigma_graph"], 2), fmt(sg["rho_sigma_ood"], 2),
                     f"{fmt(sg['rho_graph_ood_given_sigma'], 2)} ({fmt(sg['p_graph_ood_given_sigma'], 2)})"])
    lines += [_md_table(header, body), ""]
    adv = s["per_eval_set"].get("adversarial")
    if adv:
        w, pl, sg = adv["median_within"], adv["placebo"], adv["sigma"]
        lines.append(f"- Paper: within-cell ρ = +0.59 under adversarial evaluation, AWM placebo +0.69 (no difference, "
                     f"p = 0.29). Ours: {fmt(w, 2)}; graph models {fmt(pl['median_rho_graph'], 2)} vs AWM "
                     f"{fmt(pl['median_rho_awm'], 2)} (p = {fmt(pl['p_mannwhitney'], 2)}): placebo "
                     f"""{_verdict(None if not math.isfinite(_f(pl['p_mannwhitney']))
                                   else _f(pl['p_mannwhitney']) > 0.05)} """
                     f"(graph and graph-free models indistinguishable).")
        lines.append("- Paper: σ drives both (ρ(σ, graph) = −0.75, ρ(σ, OOD) = −0.48); given σ the graph-OOD "
                     f"correlation is −0.01. Ours: {fmt(sg['rho_sigma_graph'], 2)}, {fmt(sg['rho_sigma_ood'], 2)}; "
                     f"given σ {fmt(sg['rho_graph_ood_given_sigma'], 2)} (p = "
                     f"{fmt(sg['p_graph_ood_given_sigma'], 2)}): "
                     f"""{_verdict(None if not math.isfinite(_f(sg['p_graph_ood_given_sigma']))
                                   else _f(sg['p_graph_ood_given_sigma']) > 0.05)} """
                     "that no graph→error link survives conditioning"
                     + (" (one training dataset per σ: the graph error is a function of σ, so there is no variation "
                        "left to test given σ; replicates > 1 in the profile would give one)"
                        if sg.get("graph_determined_by_sigma") else "") + ".")
    mp = s.get("matched_pairs", {})
    if mp:
        body = [[NAMES.get(a, a), fmt(v["median_ratio"], 3), f"{fmt(v['ci_low'], 3)}–{fmt(v['ci_high'], 3)}",
                 fmt(v["wilcoxon_p"], 2), v["n"]] for a, v in mp.items()]
        lines += ["", "Matched pairs, adversarial set: error of each graph model over AWM on the same dataset and "
                      "seed.", "",
                  _md_table(["model", "median ratio", "95% CI", "Wilcoxon p", "pairs"], body), ""]
        sig_better = [a for a, v in mp.items() if v["wilcoxon_p"] < 0.05 and v["median_ratio"] < 1]
        if "icwm" in mp and abs(mp["icwm"]["median_ratio"] - 1) < 1e-9 and mp["icwm"]["wilcoxon_p"] >= 1:
            lines.append("- ICWM / AWM is exactly 1 on every pair: with the fully open discovered input gate ICWM is "
                         "the same network as AWM, so the graph-vs-no-graph and placebo comparisons are degenerate for "
                         "ICWM in this env.")
        plain = [a for a in ("icwm", "focus", "bcwm") if a in mp]
        if plain:
            lines.append("- Paper: receiving a graph gives no significant improvement to ICWM, FOCUS or BC-WM. Ours: "
                         + ", ".join(f"{NAMES[a]} {fmt(mp[a]['median_ratio'], 3)} (p = {fmt(mp[a]['wilcoxon_p'], 2)})"
                                     for a in plain)
                         + f": {_verdict(not any(a in sig_better for a in plain))}.")
        if "ricwm" in mp:
            r = mp["ricwm"]
            worse = r["wilcoxon_p"] < 0.05 and r["median_ratio"] > 1
            better = r["wilcoxon_p"] < 0.05 and r["median_ratio"] < 1
            lines.append(f"- Paper: the graph makes R-ICWM measurably worse than AWM. Ours: R-ICWM / AWM = "
                         f"{fmt(r['median_ratio'], 3)} (p = {fmt(r['wilcoxon_p'], 2)}): "
                         f"{_verdict(True if worse else (False if better else None))}"
                         + (" (R-ICWM is a different architecture, so this ratio also carries the recurrence, not "
                            "only the graph)" if better else "") + ".")
    sr = s.get("shift_icwm_over_awm", [])
    if sr:
        body = [[r["shift"], r["obs"], fmt(r["median_ratio"], 3), f"{fmt(r['ci_low'], 3)}–{fmt(r['ci_high'], 3)}",
                 fmt(r["wilcoxon_p"], 2), fmt(r["share_icwm_better"], 2), r["n"]] for r in sr]
        lines += ["", "Cell-paired ICWM / AWM error on the shifted layouts (all cells of both datasets, pooled over "
                      "σ).", "",
                  _md_table(["shift", "obs", "median ICWM/AWM", "95% CI", "Wilcoxon p", "share ICWM better", "cells"],
                            body), ""]
        easy = [r for r in sr if r["shift"] == "easy" and r["obs"] == "noisy"]
        if ctx.env == "give_way" and easy:
            v = easy[0]["median_ratio"]
            lines.append("- Paper: on Easy Give-Way the mask stays within 4% of AWM (ICWM/AWM = 0.96 pooled, noisy "
                         f"obs), a no-effect control. Ours: {fmt(v, 3)}: {_verdict(_in(v, 0.85, 1.15))}.")
        if ctx.env != "two_door":
            lines.append("- The stretched two_door partial-observation exception (ICWM/AWM = 0.53, p = 2.8e-15) is a "
                         "two_door result; this env has no stretched layout.")
    lines += _figure_lines(s.get("figures", []),
                           "(a) graph error of the training dataset's discovered mask against each run's adversarial "
                           "error, coloured by σ, marker by architecture; (b) matched-pair error ratio of each graph "
                           "model over AWM with its 95% bootstrap CI.")
    return "\n".join(lines)


def _section_uncertainty(ctx, s: dict) -> str:
    lines = [f"{s['n_fits']} spine-and-cloud fits (zuko NSF on the frozen spine's residuals; C-VAE: its own "
             "posterior), in-distribution transitions from each model's validation split, out-of-distribution from the "
             "adversarial set; width = std of the draws in units of the training target std, per physical dimension "
             "(derived rel.* columns left out), inflation = OOD / ID width.", ""]
    header = ["model", "fits", "ID width (IQR)", "OOD width (IQR)", "median inflation", "share > 1.5x (IQR)"]
    share = {r["model"]: r for r in s["share"]}
    body = [[NAMES.get(w["model"], w["model"]), w["n_fits"],
             f"{fmt(w['width_id'])} ({fmt(w['width_id_q25'])}–{fmt(w['width_id_q75'])})",
             f"{fmt(w['width_ood'])} ({fmt(w['width_ood_q25'])}–{fmt(w['width_ood_q75'])})",
             fmt(w["median_inflation"], 3),
             f"{fmt(share[w['model']]['median_share'], 2)} "
             f"({fmt(share[w['model']]['q25'], 2)}–{fmt(share[w['model']]['q75'], 2)})"]
            for w in s["widths"]]
    lines += [_md_table(header, body), ""]
    t = {(r["model"], r["sigma"]): r for r in s["trend"]}
    icwm = [t[k] for k in sorted(t) if k[0] == "icwm"]
    if icwm:
        lines.append("- Paper: ICWM's inflation falls with σ, 3.1x (0.01) → 2.0x (0.5) → 1.0x (0.99). Ours: "
                     + ", ".join(f"{fmt(r['median'], 3)}x (σ={r['sigma']:g})" for r in icwm)
                     + f""": {_verdict((icwm[0]['median'] > 1.5 and icwm[0]['median'] > icwm[-1]['median'])
                                       if len(icwm) > 1 else None)}"""
                     + (" (no inflation at the lowest σ: the OOD clouds are not wider than the ID ones)"
                        if icwm[0]['median'] <= 1.5 else "") + ".")
    if s.get("c6"):
        lines += ["", "**Claim C6** (paper: out of distribution the clouds widen, and the median share of dimensions "
                  "inflating > 1.5x is 14% for ICWM and 20% for AWM, ≤ 20%). Unit: one fit (one training dataset × "
                  "model); inflation > 1 by a one-sided Wilcoxon signed-rank test of each fit's log median "
                  "inflation; agree needs p < 0.05 and a share ≤ 20%, so clouds that do not widen fail it.", "",
                  _md_table(["model", "fits (n)", "median inflation", "p (inflates)", "p (narrows)",
                             "share > 1.5x", "C6"],
                            [[NAMES.get(c["model"], c["model"]), c["n_fits"], fmt(c["median_inflation"], 3),
                              fmt(c["p_inflates"]), fmt(c["p_narrows"]), fmt(c["median_share"], 2),
                              f"**{c['verdict']}**"] for c in s["c6"]]), ""]
    wt = {w["model"]: w for w in s["widths"]}
    if "cvae" in wt:
        c = wt["cvae"]
        lines.append("- Paper: C-VAE saturated, width ≈ 0.9 in and out (median inflation 0.98); regressors 0.04–0.05 "
                     f"ID, 0.10–0.11 OOD. Ours: C-VAE {fmt(c['width_id'])} / {fmt(c['width_ood'])} (inflation "
                     f"{fmt(c['median_inflation'], 3)}): {_verdict(_in(c['median_inflation'], 0.8, 1.2))} on the "
                     f"ratio, {_verdict(_f(c['width_id']) > 0.5)} on saturation (width ≈ 0.9).")
    po = s.get("share_per_obs", {})
    to = s.get("trend_per_obs", {})
    if ctx.env == "give_way" and to:
        med = {o: (float(np.median([r["median"] for r in v if r["model"] in ("icwm", "awm", "ricwm")])) if v
                   else float("nan"))
               for o, v in to.items()}
        if "full" in med and "noisy" in med:
            lines.append("- Paper: give_way full-observation fits inflate 4–7x while noisy ones stay at 1. Ours "
                         f"(median over regressors and σ): full {fmt(med['full'], 3)}x, noisy "
                         f"{fmt(med['noisy'], 3)}x: {_verdict(med['full'] > 1.5 and med['noisy'] < med['full'])}.")
    _ = po
    captions = {"uncertainty.png": "(a) mean cloud width per model in (light) and out of distribution (full colour); "
                                   "(b) inflation against training σ, median and IQR; (c) per-dimension inflation "
                                   "sorted in decreasing order on a common rank scale, median and IQR over fits (1.5x "
                                   "dotted).",
                "uncertainty-scene.png": "spine + cloud draws of each agent's next position over the scene for one "
                                         "in-distribution (green) and one out-of-distribution (red) transition; the "
                                         "agents are drawn at s_t, + marks the true s_{t+1}."}
    lines += _figure_lines(s.get("figures", []), captions)
    return "\n".join(lines)


SECTIONS = {"error-density": ("Spatial error density", _section_error_density),
            "layout-shift": ("Generalization under layout shift", _section_layout_shift),
            "mask-ablation": ("Causal-mask ablation", _section_mask_ablation),
            "structure": ("Structure vs error (towards Pearl's framework)", _section_structure),
            "uncertainty": ("Uncertainty (spine and cloud)", _section_uncertainty),
            "interventions": ("Persistent random actions against uniform ζ (beyond the paper)", _section_interventions)}


def report_sections(ctx) -> str:
    """Markdown of every analysis that has run (its ``NAME.json`` in ``ctx.results_dir``): our numbers
    beside the paper's with the statistic and an agree / disagree / inconclusive verdict per claim."""
    parts = []
    for name, (title, _) in SECTIONS.items():
        if _load(ctx, name) is None:
            continue
        parts.append(f"## {title} (`--analysis {name}`)\n\n" + render_section(ctx, name))
    if parts and ctx.profile.name == "smoke":
        parts.insert(0, "> Smoke profile: tiny datasets, 3 epochs, coarse probes; the numbers below exercise the "
                        "pipeline and say nothing about the paper's claims.")
    return "\n\n".join(parts) + ("\n" if parts else "")



def replicate_limits(values: Sequence[str] | None) -> dict[str | None, int]:
    """``["2", "error-density=1"]`` -> ``{None: 2, "error-density": 1}``: how many replicates each analysis
    uses (None: the default for the others); raises naming a bad entry."""
    out: dict[str | None, int] = {}
    for v in values or ():
        name, _, n = v.rpartition("=")
        if name and name not in ANALYSES:
            raise SystemExit(f"--analysis-replicates: unknown analysis {name!r} (known: {sorted(ANALYSES)})")
        if not n.isdigit() or int(n) < 1:
            raise SystemExit(f"--analysis-replicates: {v!r} is not N or NAME=N with N >= 1")
        out[name or None] = int(n)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.analyses --env ENV --profile P [--analysis NAME ...]``: run the
    analyses on the sweep cells finished so far, without running the sweep (safe beside a running
    ``experiments.run`` on the same store: analysis cells live in their own folders). Writes the
    analyses' files and ``analyses.md`` (every section) into ``OUT/ENV/PROFILE``."""
    global ABLATION_SIGMAS, ANALYSIS_REPLICATES, MATRIX_SIGMAS, UNCERTAINTY_SIGMAS
    import argparse
    import sys
    import time

    from icwm_mj.sweep import CellStore, SweepContext, build_plan, load_profile

    ap = argparse.ArgumentParser(prog="python -m experiments.analyses", description=main.__doc__.splitlines()[0])
    ap.add_argument("--env", required=True)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--profile-file", default=None)
    ap.add_argument("--out", default="runs")
    ap.add_argument("--analysis", nargs="+", default=["all"], help="names, or all")
    ap.add_argument("--ablation-sigmas", nargs="+", type=float, default=None,
                    help="retrain the mask ablation at these σ only (default: all)")
    ap.add_argument("--replicates", nargs="+", default=None,
                    help="use the models of the first N replicates of each cell only (default: all); NAME=N for "
                         "one analysis, e.g. 2 error-density=1")
    ap.add_argument("--uncertainty-sigmas", nargs="+", type=float, default=None,
                    help=f"σ of the spine-and-cloud fits (default {UNCERTAINTY_SIGMAS})")
    ap.add_argument("--render-only", action="store_true",
                    help="only re-render NAME.md and analyses.md from the NAME.json files already there")
    ap.add_argument("--matrix-sigmas", nargs="*", type=float, default=None,
                    help=f"σ of the matrix-gate ablation (default {MATRIX_SIGMAS}; none: skip it)")
    args = ap.parse_args(argv)
    if args.ablation_sigmas:
        ABLATION_SIGMAS = tuple(args.ablation_sigmas)
    limits = replicate_limits(args.replicates)
    if args.matrix_sigmas is not None:
        MATRIX_SIGMAS = tuple(args.matrix_sigmas)
    if args.uncertainty_sigmas:
        UNCERTAINTY_SIGMAS = tuple(args.uncertainty_sigmas)
    from icwm_mj.sweep.profile import ProfileError

    try:
        profile = load_profile(args.env, args.profile, path=args.profile_file)
    except ProfileError as err:                       # a bad env or preset: one line, exit 2, nothing written
        print(f"experiments.analyses: {err}", file=sys.stderr)
        return 2
    root = Path(args.out)
    out_dir = root / args.env / args.profile
    out_dir.mkdir(parents=True, exist_ok=True)
    pins_path = out_dir / "experts.json"      # the experts experiments.run pinned at the sweep's first run
    pins = json.loads(pins_path.read_text()) if pins_path.exists() else {}
    experts = {(k.split("|")[0], int(k.split("|")[1]), k.split("|")[2]): v for k, v in pins.items()}
    ctx = SweepContext(args.env, profile, root, out_dir, build_plan(profile, experts=experts), CellStore(root))
    names = list(ANALYSES) if args.analysis == ["all"] else args.analysis
    failed = 0
    for name in ([] if args.render_only else names):
        t0 = time.time()
        print(f"[analyses] {name} ...", flush=True)
        ANALYSIS_REPLICATES = limits.get(name, limits.get(None))
        try:
            ANALYSES[name](ctx)
            print(f"[analyses] {name}: {time.time() - t0:.0f} s", flush=True)
        except Exception:  # noqa: BLE001 - one failing analysis does not lose the others
            import traceback

            traceback.print_exc()
            failed += 1
    atomic_write_text(out_dir / "analyses.md", uniform_tables(f"# {args.env}: out-of-distribution analyses (profile "
                                                              f"`{args.profile}`, cells finished so far)\n\n"
                                                              + report_sections(ctx)))
    print(f"[analyses] wrote {out_dir / 'analyses.md'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["ANALYSES", "error_density", "layout_shift", "load_maps", "map_cell", "mask_ablation", "probe_cell",
           "report_sections", "structure", "uncertainty"]
