"""``error-density``: per-cell error maps of every model on the grid probes (collected once per
observation mode), zone ratio r_z with its test, BH-flagged cells; persistence and the linear fit on the
same probes beside every model; the paper's table (tab:ed-all) beside ours."""

from __future__ import annotations

from typing import Sequence

from icwm_mj.analyses.common import (
    DEFAULT_OPTIONS,
    MODEL_ORDER,
    NAMES,
    AnalysisOptions,
    analysis_settings,
    as_float,
    base_layout,
    md_table,
    model_cells,
    row_base,
    section,
    sigma_label,
    verdict,
    write_csv,
    write_summary,
)
from icwm_mj.analyses.maps import maps_for
from icwm_mj.envs.navigation import LIDAR_RANGE
from icwm_mj.evaluation import error_density as ed
from icwm_mj.evaluation.paper import PAPER_ED_GIVE_WAY
from icwm_mj.sweep.report import fmt


def error_density(ctx, opts: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
    """Per-cell error maps, r_z, flagged cells and the paper's table for every model of the sweep."""
    from icwm_mj.viz.ood import density_scale, error_density_figure

    models = model_cells(ctx, opts)
    rows, table, panels, owner = [], [], {}, {}
    layout = base_layout(ctx.env, ctx.profile.agents[0])
    res = None
    for m in models:
        maps = maps_for(ctx, m, None, flag=True)
        s = {who: ed.summarize_maps(v) for who, v in maps.items()}
        base = row_base(m)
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
        if m.tags["agents"] == ctx.profile.agents[0] and (m.tags["sigma"] in opts.fig_sigmas or m.tags["sigma"] == 0.0):
            cen, vals, flagged = ed.merged_cells(maps["model"])
            zone = ed.interaction_zone(layout, cen, maps["model"][0].grid.pin_position)
            res = maps["model"][0].grid.resolution
            key = (f"{NAMES.get(m.tags['model'], m.tags['model'])} {sigma_label(m.tags['sigma'])}",
                   f"{m.tags['obs']} / {m.tags['regime']}")
            owner[key] = m.tags["model"]
            panels[key] = {
                "centres": cen, "values": vals, "flagged": flagged, "zone": zone,
                "pins": [mp.grid.pin_position for mp in maps["model"]],
                "label": f"e={fmt(s['model']['err'])} r_z={fmt(s['model']['r_z'], 2)} "
                         f"(persist. e={fmt(s['persistence']['err'])})"}
    ctx.add_rows("error-density", rows)
    write_csv(ctx.results_dir / "error-density.csv", table)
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
    summary = {"env": ctx.env, "profile": ctx.profile.name, "settings": analysis_settings(ctx), "table": table,
               "figures": [f.name for f in figs]}
    write_summary(ctx, "error-density", summary, opts)
    return summary


def _identical_models(table: Sequence[dict], a: str, b: str) -> list[float]:
    """σ values at which models a and b have the same error in every condition (to 1e-9)."""
    out = []
    for sigma in sorted({r["sigma"] for r in table}):
        ra = {(r["obs"], r["regime"]): as_float(r["model_err"])
              for r in table if r["model"] == a and r["sigma"] == sigma}
        rb = {(r["obs"], r["regime"]): as_float(r["model_err"])
              for r in table if r["model"] == b and r["sigma"] == sigma}
        if ra and ra.keys() == rb.keys() and all(abs(ra[k] - rb[k]) <= 1e-9 * max(abs(ra[k]), 1e-300) for k in ra):
            out.append(sigma)
    return out


@section('error-density', 'Spatial error density')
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
            row += [fmt(r["model_err"]), f"{'**' + rz + '**' if as_float(r['model_r_z']) > 1 else rz} "
                                          f"({fmt(r['model_p_zone'], 2)})",
                    fmt(r.get("model_flagged_share"), 2), f"{fmt(r['persistence_err'])} / "
                                                           f"{fmt(r['persistence_r_z'], 2)}",
                    f"{fmt(r['linear_err'])} / {fmt(r['linear_r_z'], 2)}"]
        if paper:
            for o, rg in conds:
                v = paper.get((o, rg), {}).get(model, {}).get(sigma)
                row.append(f"{v[0]} / {v[1]}" if v else "–")
        body.append(row)
    lines.append(md_table(header, body))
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
                big = None if as_float(hi["model_p_zone"]) > 0.05 else as_float(hi["model_r_z"]) > 1
                small = as_float(lo["model_r_z"]) < 1
                claims.append(f"- Paper: {NAMES[model]} (full, N) carries a large bay ratio at σ = 0.99 "
                              f"({PAPER_ED_GIVE_WAY[('full', 'normal')][model][0.99][1]}) that falls below 1 at σ = "
                              f"0.01 ({PAPER_ED_GIVE_WAY[('full', 'normal')][model][0.01][1]}). Ours: r_z = "
                              f"{fmt(hi['model_r_z'], 3)} (p = {fmt(hi['model_p_zone'], 2)}) at 0.99: "
                              f"{verdict(big)}; {fmt(lo['model_r_z'], 3)} (p = {fmt(lo['model_p_zone'], 2)}) at "
                              f"0.01: {verdict(small)}.")
        c, i = get("cvae", 0.99), get("icwm", 0.99)
        if c and i:
            ok = as_float(c["model_r_z"]) < as_float(i["model_r_z"])
            claims.append("- Paper: C-VAE's map is much flatter than the causal models' at σ = 0.99 (bay ratio 2.46 "
                          f"vs ICWM 48.96). Ours: C-VAE r_z = {fmt(c['model_r_z'], 3)} vs ICWM "
                          f"{fmt(i['model_r_z'], 3)}: {verdict(ok)}.")
        levels = []
        for sigma in (0.99, 0.5, 0.01):
            r = get("icwm", sigma)
            pv = PAPER_ED_GIVE_WAY[("full", "normal")]["icwm"][sigma][0]
            if r:
                ok = 1 / 3 <= as_float(r["model_err"]) / pv <= 3
                levels.append(f"σ = {sigma:g}: ours {fmt(r['model_err'])} vs paper {pv} ({verdict(ok)}, within 3x; "
                              f"persistence {fmt(r['persistence_err'])}, linear {fmt(r['linear_err'])})")
        if levels:
            claims.append("- Global error level, ICWM full/N (Eq. err-dyn normalized by the training targets' std, so "
                          "it compares within an env only): " + "; ".join(levels) + ".")
    if ctx.env == "navigation":
        above = [r for r in t if as_float(r["model_r_z"]) > 1]
        claims.append(f"- Paper: in navigation r_z > 1 for every model (the lidar disc). Ours: {len(above)} of "
                      f"{len(t)} rows above 1: {verdict(len(above) == len(t))}.")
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
