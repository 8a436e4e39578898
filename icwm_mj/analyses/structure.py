"""``structure``: graph error vs OOD error over the sweep's models; σ conditioning, AWM placebo, matched
pairs, the cell-paired ICWM/AWM ratio on the shifted layouts."""

from __future__ import annotations

import dataclasses
import json
import math
from typing import Any

import numpy as np

from icwm_mj.analyses.common import (
    DEFAULT_OPTIONS,
    NAMES,
    AnalysisOptions,
    as_float,
    figure_lines,
    in_range,
    md_table,
    section,
    shift_names,
    verdict,
    write_csv,
    write_summary,
)
from icwm_mj.analyses.maps import maps_for
from icwm_mj.evaluation import structure as st
from icwm_mj.sweep.report import fmt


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
                        "graph_error": as_float(g), "graph_shd": as_float(s.get("shd")),
                        "ood_error": as_float(r["delta_variance"]),
                        "replicate": m.tags.get("replicate", 0)})
    return out


def structure(ctx, opts: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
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
        for sh in shift_names(ctx.env):
            a_all, b_all, per_sigma = [], [], []
            for sigma in sorted(set(ctx.profile.sigmas)):
                mi = ctx.cells("model", model="icwm", obs=obs, sigma=float(sigma),
                               regime=ctx.profile.regimes[0].name, agents=agents)
                ma = ctx.cells("model", model="awm", obs=obs, sigma=float(sigma),
                               regime=ctx.profile.regimes[0].name, agents=agents)
                if not mi or not ma:
                    continue
                ei = maps_for(ctx, mi[0], sh, flag=False)["model"]
                ea = maps_for(ctx, ma[0], sh, flag=False)["model"]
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
    write_csv(ctx.results_dir / "structure.csv", rows)
    figs = []
    if adv:
        figs.append(structure_figure(ctx.figures_dir / "structure.png", adv, out["matched_pairs"],
                                     title=f"{ctx.env}: structural error vs adversarial error").name)
    out["figures"] = figs
    write_summary(ctx, "structure", out, opts)
    return out


@section('structure', "Structure vs error (towards Pearl's framework)")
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
    lines += [md_table(header, body), ""]
    adv = s["per_eval_set"].get("adversarial")
    if adv:
        w, pl, sg = adv["median_within"], adv["placebo"], adv["sigma"]
        lines.append(f"- Paper: within-cell ρ = +0.59 under adversarial evaluation, AWM placebo +0.69 (no difference, "
                     f"p = 0.29). Ours: {fmt(w, 2)}; graph models {fmt(pl['median_rho_graph'], 2)} vs AWM "
                     f"{fmt(pl['median_rho_awm'], 2)} (p = {fmt(pl['p_mannwhitney'], 2)}): placebo "
                     f"""{verdict(None if not math.isfinite(as_float(pl['p_mannwhitney']))
                                   else as_float(pl['p_mannwhitney']) > 0.05)} """
                     f"(graph and graph-free models indistinguishable).")
        lines.append("- Paper: σ drives both (ρ(σ, graph) = −0.75, ρ(σ, OOD) = −0.48); given σ the graph-OOD "
                     f"correlation is −0.01. Ours: {fmt(sg['rho_sigma_graph'], 2)}, {fmt(sg['rho_sigma_ood'], 2)}; "
                     f"given σ {fmt(sg['rho_graph_ood_given_sigma'], 2)} (p = "
                     f"{fmt(sg['p_graph_ood_given_sigma'], 2)}): "
                     f"""{verdict(None if not math.isfinite(as_float(sg['p_graph_ood_given_sigma']))
                                   else as_float(sg['p_graph_ood_given_sigma']) > 0.05)} """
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
                  md_table(["model", "median ratio", "95% CI", "Wilcoxon p", "pairs"], body), ""]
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
                         + f": {verdict(not any(a in sig_better for a in plain))}.")
        if "ricwm" in mp:
            r = mp["ricwm"]
            worse = r["wilcoxon_p"] < 0.05 and r["median_ratio"] > 1
            better = r["wilcoxon_p"] < 0.05 and r["median_ratio"] < 1
            lines.append(f"- Paper: the graph makes R-ICWM measurably worse than AWM. Ours: R-ICWM / AWM = "
                         f"{fmt(r['median_ratio'], 3)} (p = {fmt(r['wilcoxon_p'], 2)}): "
                         f"{verdict(True if worse else (False if better else None))}"
                         + (" (R-ICWM is a different architecture, so this ratio also carries the recurrence, not "
                            "only the graph)" if better else "") + ".")
    sr = s.get("shift_icwm_over_awm", [])
    if sr:
        body = [[r["shift"], r["obs"], fmt(r["median_ratio"], 3), f"{fmt(r['ci_low'], 3)}–{fmt(r['ci_high'], 3)}",
                 fmt(r["wilcoxon_p"], 2), fmt(r["share_icwm_better"], 2), r["n"]] for r in sr]
        lines += ["", "Cell-paired ICWM / AWM error on the shifted layouts (all cells of both datasets, pooled over "
                      "σ).", "",
                  md_table(["shift", "obs", "median ICWM/AWM", "95% CI", "Wilcoxon p", "share ICWM better", "cells"],
                            body), ""]
        easy = [r for r in sr if r["shift"] == "easy" and r["obs"] == "noisy"]
        if ctx.env == "give_way" and easy:
            v = easy[0]["median_ratio"]
            lines.append("- Paper: on Easy Give-Way the mask stays within 4% of AWM (ICWM/AWM = 0.96 pooled, noisy "
                         f"obs), a no-effect control. Ours: {fmt(v, 3)}: {verdict(in_range(v, 0.85, 1.15))}.")
        if ctx.env != "two_door":
            lines.append("- The stretched two_door partial-observation exception (ICWM/AWM = 0.53, p = 2.8e-15) is a "
                         "two_door result; this env has no stretched layout.")
    lines += figure_lines(s.get("figures", []),
                           "(a) graph error of the training dataset's discovered mask against each run's adversarial "
                           "error, coloured by σ, marker by architecture; (b) matched-pair error ratio of each graph "
                           "model over AWM with its 95% bootstrap CI.")
    return "\n".join(lines)
