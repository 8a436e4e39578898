"""``interventions`` (issue 29): each collection regime's random-action process ζ against the paper's
uniform ζ at the same budget, paired by dataset."""

from __future__ import annotations

import numpy as np

from icwm_mj.analyses.common import (
    DEFAULT_OPTIONS,
    AnalysisOptions,
    as_float,
    section,
    write_csv,
    write_summary,
)
from icwm_mj.collect.active import TARGETING_FIELDS, resolve_targeting
from icwm_mj.collect.mixture import TARGETED
from icwm_mj.sweep.report import fmt, stage_times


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


def interventions(ctx, opts: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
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
        ds = ctx.dataset(d.pop("cell"))
        d["success"] = _collection_success(ds)
        d["targeting_seconds"] = float(ds.manifest.get("intervention_seconds", 0.0))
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
    write_csv(ctx.results_dir / "interventions.csv", table)
    # the cost of targeting (surrogate refits + candidate scoring) against the whole sweep's cell time
    targeted = [name for name, r in regimes.items() if r.intervention in TARGETED]
    sweep_s = sum(t["seconds"] for t in stage_times(ctx.plan, ctx.store).values()) if targeted else 0.0
    cost = {}
    for name in targeted:
        secs = [d["targeting_seconds"] for k, d in data.items() if k[0] == name]
        cost[name] = {"intervention_seconds": float(sum(secs)), "datasets": len(secs), "sweep_seconds": sweep_s,
                      "fraction": float(sum(secs)) / sweep_s if sweep_s > 0 else float("nan")}
    summary = {"env": ctx.env, "profile": ctx.profile.name, "reference": ref,
               "regimes": {n: _describe(r) for n, r in regimes.items()}, "table": table, "cost": cost}
    write_summary(ctx, "interventions", summary, opts)
    return summary


def _describe(r) -> dict:
    """A regime's ζ as the summary states it: kind and time scale, and a targeted ζ's settings."""
    d = {"intervention": r.intervention, "steps": r.intervention_steps}
    if r.intervention in TARGETED:
        vals = resolve_targeting(r.intervention, *(getattr(r, f) for f in TARGETING_FIELDS))
        d.update(zip(("rounds", "candidates", "members", "epochs"), vals))
    return d


@section('interventions', 'Persistent random actions against uniform ζ, and targeted π_int (beyond the paper)')
def _section_interventions(ctx, s: dict) -> str:
    ref, regs = s["reference"], s["regimes"]
    t = s["table"]
    lines = [f"Each regime's random-action process ζ against the paper's uniform ζ (`{ref}`), same transitions per "
             "dataset, paired by (σ, replicate, model); unit: one training dataset. Ratio = median of ours / "
             "uniform over the pairs (< 1: lower with ours), p: two-sided Wilcoxon signed-rank on the log ratios "
             "(success: on the differences), n pairs. Regimes: " + ", ".join(
                 f"`{n}` = {r['intervention']}" + (
                     f" ({r['rounds']} rounds, the first uniform; argmax over M = {r['candidates']} uniform "
                     f"candidates; N = {r['members']} AWM members, {r['epochs']} epochs per refit)"
                     if "rounds" in r else
                     f" ({r['steps']:g} steps)" if r["intervention"] != "uniform" else "")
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
        if r["quantity"] == "delta_variance" and r["eval_set"] == "adversarial" and np.isfinite(as_float(r["p"])):
            inreach = as_float(r.get("ours_vs_persistence")) < 1 and as_float(r.get("ours_vs_persistence")) < as_float(
                r.get("linear_vs_persistence"))
            if r["p"] < 0.05:
                found.append(f"{r['regime']} {r['model']}: {fmt(r['ratio'])}× uniform's adversarial Δ_variance "
                             f"(p = {fmt(r['p'])}, n = {r['n']}; "
                             + ("beats persistence and the linear fit" if inreach else
                                "still loses to persistence or the linear fit: not a finding about the physics")
                             + ")")
    reach = [f"{r['regime']} {r['model']} at σ = {r['sigma']:g}: {fmt(r['ratio'])}× ({r['lower_in']} of {r['n']} "
             "pairs lower)" for r in by if r["in_reach"]]
    for name, c in s.get("cost", {}).items():
        lines += ["", f"Cost of targeting (`{name}`): {c['intervention_seconds']:.1f} s of surrogate refits and "
                  f"candidate scoring over its {c['datasets']} datasets, {fmt(100 * c['fraction'])}% of the "
                  f"sweep's {c['sweep_seconds'] / 60:.1f} cell-minutes."]
    lines += ["", "**Reading.** " + ("; ".join(found) + "." if found else
                                     "No other ζ changed the adversarial Δ_variance significantly (p < 0.05).")
              + (" Where the models are in reach: " + "; ".join(reach) + "." if reach else
                 " At no σ are both ζ's models in reach of persistence and the linear fit.")]
    return "\n".join(lines)
