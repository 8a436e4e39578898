"""``layout-shift``: the same models on the env's shifted layouts; ρ_dyn, ρ_pos; Δ(x, y); novel cells;
give_way's regions and the velocity-channel split; the paper's table (tab:shift-all) and ranges beside ours."""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from icwm_mj.analyses.common import (
    DEFAULT_OPTIONS,
    MODEL_ORDER,
    NAMES,
    AnalysisOptions,
    as_float,
    base_layout,
    figure_lines,
    in_range,
    md_table,
    model_cells,
    row_base,
    section,
    shift_names,
    shifted_layout,
    sigma_label,
    verdict,
    write_csv,
    write_summary,
)
from icwm_mj.analyses.maps import maps_for
from icwm_mj.evaluation import error_density as ed
from icwm_mj.evaluation import layout_shift as ls
from icwm_mj.evaluation.paper import PAPER_SHIFT_GIVE_WAY, PAPER_SHIFT_RANGES
from icwm_mj.sweep.report import fmt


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


def layout_shift(ctx, opts: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
    """ρ_dyn/ρ_pos on every shifted layout, Δ(x, y), novel cells, regions and the velocity split."""
    from icwm_mj.viz.ood import delta_figure

    shifts = shift_names(ctx.env)
    agents = ctx.profile.agents[0]
    source_layout = base_layout(ctx.env, agents)
    layouts = {sh: shifted_layout(ctx.env, agents, sh) for sh in shifts}
    models = model_cells(ctx, opts, agents=agents)
    rows, ratios, novel, region_rows, dpanels = [], [], [], [], {}
    surfaces: dict[tuple, dict[str, ls.DeltaSurface]] = {}
    source_maps: dict[str, dict[str, list[ed.ErrorMap]]] = {}
    shifted_maps: dict[tuple[str, str], dict[str, list[ed.ErrorMap]]] = {}
    res = None
    for m in models:
        src = maps_for(ctx, m, None, flag=True)
        source_maps[m.key] = src
        base = row_base(m)
        for sh in shifts:
            shm = maps_for(ctx, m, sh, flag=False)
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
                    and m.tags["sigma"] in opts.fig_sigmas and m.tags["model"] in ("icwm", "ricwm", "awm", "cvae")):
                s_ = per["err"]
                val = np.where(s_.novel, np.nan, s_.delta)
                cen, d, _ = _merge_by_centre(s_.centres, val, s_.novel)
                _, raw, nov = _merge_by_centre(s_.centres, s_.shifted, s_.novel)
                dpanels[(f"{NAMES[m.tags['model']]} {sigma_label(m.tags['sigma'])}", sh)] = {
                    "centres": cen, "delta": d, "shifted": raw, "novel": nov,
                    "label": f"ρ_dyn={fmt(rat['model'].rho_dyn, 2)} ρ_pos={fmt(rat['model'].rho_pos, 2)}"
                             + (f" novel/shared={fmt(ns.ratio, 2)}" if ns.n_novel else "")}
    ctx.add_rows("layout-shift", rows)
    write_csv(ctx.results_dir / "layout-shift.csv", ratios)
    write_csv(ctx.results_dir / "layout-shift-novel.csv", novel)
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
        write_csv(ctx.results_dir / "layout-shift-regions.csv", region_rows)
        write_csv(ctx.results_dir / "layout-shift-velocity.csv", velocity)
    summary = {"env": ctx.env, "shifts": shifts, "ratios": ratios, "novel": novel, "regions": region_rows,
               "velocity": velocity, "figures": figs}
    write_summary(ctx, "layout-shift", summary, opts)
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
            lay = shifted_layout(ctx.env, m.tags["agents"], sh)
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
                lay = shifted_layout(ctx.env, ms["icwm"].tags["agents"], lay_name)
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


@section('layout-shift', 'Generalization under layout shift')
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
    lines += [f"At σ = {sig:g}:" if sig is not None else "", "", md_table(header, body), ""]
    for sh in s["shifts"]:
        rng = PAPER_SHIFT_RANGES.get((ctx.env, sh))
        sel = [r for r in ratios
               if r["shift"] == sh and r["sigma"] == sig and r["model"] in ("icwm", "ricwm", "awm", "cvae")]
        if not rng or not sel:
            continue
        md, mp = float(np.median([r["rho_dyn"] for r in sel])), float(np.median([r["rho_pos"] for r in sel]))
        ok_d, ok_p = in_range(md, *rng["rho_dyn"]), in_range(mp, *rng["rho_pos"])
        lines.append(f"- {sh}: paper ρ_dyn in {rng['rho_dyn']}, ρ_pos in {rng['rho_pos']}; ours (median over models, "
                     f"obs, regimes at σ = {sig:g}) ρ_dyn = {fmt(md, 2)} ({verdict(ok_d)}), ρ_pos = {fmt(mp, 2)} "
                     f"({verdict(ok_p)}).")
    nov = [n for n in s["novel"] if n["n_novel"] > 0]
    if nov:
        lines += ["", "Novel cells (reachable only on the shifted layout): median err there over the shared-cell "
                      "median.", ""]
        body = [[n["shift"], n["obs"], n["regime"], NAMES.get(n["model"], n["model"]), f"{n['sigma']:g}", n["n_novel"],
                 fmt(n["median_novel"]), fmt(n["median_shared"]), fmt(n["ratio"], 3), fmt(n["share_above_5x"], 2)]
                for n in nov if n["model"] in ("icwm", "awm", "ricwm", "cvae")]
        lines += [md_table(["shift", "obs", "regime", "model", "σ", "novel cells (both datasets)", "median novel",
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
                         f"(our widened bay is reachable over its whole width): {verdict(ok)}.")
    if s.get("velocity"):
        v = s["velocity"]
        lines += ["", "Velocity channel: median log10 err_vel of R-ICWM minus ICWM per region (below 0: R-ICWM better) "
                  "against the region's median training speed.", ""]
        body = [[x["layout"], f"{x['sigma']:g}", x["region"], fmt(x["speed"], 3), fmt(x["delta_log10"], 2)]
                for x in v]
        lines += [md_table(["layout", "σ", "region", "training speed (m/s)", "Δlog10 R-ICWM − ICWM"], body), ""]
        notch = [x for x in v
                 if x["region"] == "notch" and x["layout"] == "source" and math.isfinite(as_float(x["delta_log10"]))]
        wall = [x for x in v
                if x["region"] == "wall" and x["layout"] == "source" and math.isfinite(as_float(x["delta_log10"]))]
        if notch and wall:
            nm, wm = (float(np.median([x["delta_log10"] for x in notch])),
                      float(np.median([x["delta_log10"] for x in wall])))
            lines.append("- Paper: R-ICWM's edge grows as the training speed drops (Wall −0.11..+0.34, Notch −0.55 at "
                         f"σ = 0.5, −1.26 at 0.99). Ours (source layout, median over σ): Wall {fmt(wm, 2)}, Notch "
                         f"{fmt(nm, 2)}: {verdict(nm < wm and nm < 0)}.")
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
    lines += figure_lines(s.get("figures", []), captions)
    return "\n".join(lines)
