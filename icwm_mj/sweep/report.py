"""``report.md`` of a sweep: what ran, how long each stage took, failures, and the paper's claims
C3 / C4 / C5 tested on the results table, each with its numbers, its test and a verdict
(agree / disagree / inconclusive) that never claims more than the numbers show.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from icwm_mj.sweep.cells import CellStore
from icwm_mj.sweep.plan import Plan
from icwm_mj.sweep.results import Results
from icwm_mj.sweep.stages import STAGE_ORDER
from icwm_mj.sweep.stats import stratified_spearman, verdict

ALPHA = 0.05


def _fmt(x: float, nd: int = 3) -> str:
    if x is None or not np.isfinite(x):
        return "n/a"
    if x != 0 and (abs(x) < 1e-3 or abs(x) >= 1e4):
        return f"{x:.{nd - 1}e}"
    return f"{x:.{nd}f}"


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parents[2], timeout=10).stdout.strip() or "?"
    except (OSError, subprocess.SubprocessError):
        return "?"


def _versions() -> str:
    out = [f"python {sys.version.split()[0]}"]
    for mod in ("numpy", "scipy", "torch", "mujoco", "pyarrow"):
        try:
            out.append(f"{mod} {__import__(mod).__version__}")
        except ImportError:
            pass
    return ", ".join(out)


def stage_times(plan: Plan, store: CellStore) -> dict[str, dict[str, float]]:
    """Per stage: cells done and summed cell seconds (over every run that produced them)."""
    out: dict[str, dict[str, float]] = {}
    for c in plan.cells:
        rec = store.done_record(c)
        s = out.setdefault(c.stage, {"cells": 0, "done": 0, "seconds": 0.0, "failed": 0})
        s["cells"] += 1
        if rec is not None:
            s["done"] += 1
            s["seconds"] += float(rec.get("seconds", 0.0))
        elif store.failure(c) is not None:
            s["failed"] += 1
    return out


# ---------------------------------------------------------------------- claims
def claim_c3(r: Results) -> dict[str, Any]:
    d = r.where(row_kind="discovery", metric="normalized_spectral")
    d = d.mask(d["sigma"] > 0)
    if len(d) < 3:
        return {"verdict": "inconclusive", "text": "no discovery rows at σ > 0."}
    keys = list(zip(d["obs"], d["regime"], d["agents"], d["mask"]))
    res = stratified_spearman(d["sigma"], d["value"], keys)
    lines = ["| obs | regime | agents | algorithm | graph error at each σ (low → high) | Spearman ρ(σ, error) |",
             "|---|---|---|---|---|---|"]
    for (obs, regime, agents, alg), g in d.groups("obs", "regime", "agents", "mask"):
        sig = sorted(set(g["sigma"]))
        vals = ", ".join(f"{s:g}: {_fmt(np.median(g.where(sigma=s)['value']))}" for s in sig)
        lines.append(f"| {obs} | {regime} | {agents} | {alg} | {vals} | "
                     f"{_fmt(res.per_group.get(str((obs, regime, agents, alg)), float('nan')), 2)} |")
    v = verdict(res.rho, res.p, -1)
    text = (f"Within-group Spearman of σ and graph error (normalized spectral distance to the ground truth's "
            f"typical graph), groups = (obs, regime, agents, algorithm), pooled ρ = {_fmt(res.rho, 2)} over "
            f"{res.n} datasets in {res.groups} groups, permutation p = {_fmt(res.p)} (σ shuffled within "
            f"groups). Expected: ρ < 0.\n\n" + "\n".join(lines))
    return {"verdict": v, "text": text, "rho": res.rho, "p": res.p}


def claim_c4(r: Results, sweep_models: list[str]) -> dict[str, Any]:
    a = r.where(row_kind="model", eval_set="adversarial", metric="delta_variance")
    a = a.mask((a["member"] >= 0) & (a["sigma"] > 0) & np.isfinite(a["value"]))
    a = a.where(model=sweep_models)
    if len(a) < 3:
        return {"verdict": "inconclusive", "text": "no adversarial model rows at σ > 0."}
    keys = list(zip(a["obs"], a["regime"], a["agents"], a["model"]))
    res = stratified_spearman(a["sigma"], a["value"], keys)
    v1 = verdict(res.rho, res.p, -1)
    lines = ["| obs | regime | model | median Δ_var at lowest σ | at highest σ | fold (low / high) | ρ(σ, Δ_var) |",
             "|---|---|---|---|---|---|---|"]
    folds = []
    for (obs, regime, agents, model), g in a.groups("obs", "regime", "agents", "model"):
        sig = sorted(set(g["sigma"]))
        lo, hi = np.median(g.where(sigma=sig[0])["value"]), np.median(g.where(sigma=sig[-1])["value"])
        fold = lo / hi if hi > 0 else float("nan")
        folds.append(fold)
        lines.append(f"| {obs} | {regime} | {model} | {_fmt(lo)} | {_fmt(hi)} | {_fmt(fold, 2)} | "
                     f"{_fmt(res.per_group.get(str((obs, regime, agents, model)), float('nan')), 2)} |")
    part1 = (f"**(a) adversarial error falls with σ.** Within-group Spearman of σ and adversarial "
             f"Δ_variance (= MSE / Var), groups = (obs, regime, agents, model), one point per seed: pooled ρ = "
             f"{_fmt(res.rho, 2)} over {res.n} points in {res.groups} groups, permutation p = {_fmt(res.p)}. "
             f"Largest fold from the lowest to the highest σ: {_fmt(np.nanmax(folds) if folds else np.nan, 2)}x "
             f"(the paper: up to two orders of magnitude). Verdict (a): **{v1}**.\n\n" + "\n".join(lines))
    # (b) ICWM / R-ICWM lowest at high σ
    top = max(a["sigma"])
    h = a.where(sigma=top)
    best_lines, wins, n_groups = [], 0, 0
    for (obs, regime), g in h.groups("obs", "regime"):
        med = {m: float(np.median(g.where(model=m)["value"])) for m in sweep_models if len(g.where(model=m))}
        if not med:
            continue
        n_groups += 1
        best = min(med, key=med.get)
        wins += best in ("icwm", "ricwm")
        ranked = ", ".join(f"{m} {_fmt(v)}" for m, v in sorted(med.items(), key=lambda kv: kv[1]))
        best_lines.append(f"{obs}/{regime}: best {best} ({ranked})")
    pairs = []
    for (_obs, _regime, _seed), g in h.groups("obs", "regime", "seed"):
        ic, aw = g.where(model="icwm")["value"], g.where(model="awm")["value"]
        if len(ic) == 1 and len(aw) == 1 and ic[0] > 0 and aw[0] > 0:
            pairs.append(np.log(ic[0] / aw[0]))
    if len(pairs) >= 5 and np.any(np.asarray(pairs) != 0):
        w = stats.wilcoxon(pairs)
        ratio, pw = float(np.exp(np.median(pairs))), float(w.pvalue)
    else:
        ratio, pw = float(np.exp(np.median(pairs))) if pairs else float("nan"), float("nan")
    if n_groups and wins == n_groups and np.isfinite(pw) and pw < ALPHA and ratio < 1:
        v2 = "agree"
    elif np.isfinite(pw) and pw < ALPHA and ratio > 1:
        v2 = "disagree"
    else:
        v2 = "inconclusive"
    part2 = (f"**(b) ICWM / R-ICWM lowest at high σ (σ = {top:g}).** ICWM or R-ICWM has the lowest median "
             f"adversarial Δ_variance in {wins} of {n_groups} (obs, regime) groups: " + "; ".join(best_lines) +
             f". Paired ICWM vs AWM (same obs, regime, seed): median ratio {_fmt(ratio, 3)}, two-sided Wilcoxon "
             f"signed-rank p = {_fmt(pw)} over {len(pairs)} pairs" +
             (" (ICWM's and AWM's errors are identical in every pair)"
              if pairs and np.allclose(pairs, 0.0, atol=1e-9) else "") +
             f". Verdict (b): **{v2}** (agree needs ICWM/R-ICWM "
             f"best in every group and ICWM significantly below AWM).")
    overall = v1 if v1 == v2 else ("disagree" if "disagree" in (v1, v2) else "inconclusive")
    return {"verdict": overall, "text": part1 + "\n\n" + part2, "parts": {"a": v1, "b": v2}}


def claim_c5(r: Results) -> dict[str, Any]:
    from icwm_mj.viz.sweep import common_cause_table

    table = common_cause_table(r)
    if not table:
        return {"verdict": "inconclusive", "text": "no adversarial rows with a graph error."}
    lines = ["| model | ρ before (cells = obs × model, σ pooled) | p | ρ after (cells = obs × model × σ) | p | "
             "points / cells after |", "|---|---|---|---|---|---|"]
    for t in table:
        b, a = t["before"], t["after"]
        lines.append(f"| {t['model']} | {_fmt(b.rho, 2)} | {_fmt(b.p)} | {_fmt(a.rho, 2)} | {_fmt(a.p)} | "
                     f"{a.n} / {a.groups} |")
    allrow = next(t for t in table if t["model"] == "all")
    awm = next((t for t in table if t["model"] == "awm"), None)
    before, after = allrow["before"], allrow["after"]
    masked_after = [rho for t in table if t["model"] not in ("all", "awm") for rho in t["after"].per_group.values()]
    awm_after = list(awm["after"].per_group.values()) if awm else []
    mw = (float(stats.mannwhitneyu(awm_after, masked_after).pvalue)
          if len(awm_after) >= 2 and len(masked_after) >= 2 else float("nan"))
    enough = after.groups >= 4 and after.n >= 20
    if (before.p < ALPHA and before.rho > 0 and enough and after.p >= ALPHA and abs(after.rho) < 0.2
            and awm is not None and awm["before"].p < ALPHA and awm["before"].rho > 0):
        v = "agree"
    elif enough and after.p < ALPHA and after.rho > 0:
        v = "disagree"
    else:
        v = "inconclusive"
    text = ("Spearman of the graph error of each model's training dataset (PCMCI+ graph; AWM never sees it) and "
            "its adversarial Δ_variance, within cells, pooled as the n-weighted mean ρ with a within-cell "
            "permutation p (the paper's cell: env, observation, σ, architecture; its pooled values: +0.59 before, "
            "-0.01 after, AWM +0.69). Within a σ cell graph error varies only across sample regimes and "
            "replicates, so the 'after' test has few points per cell here.\n\n" + "\n".join(lines) +
            f"\n\nPer-cell 'after' ρ, AWM vs graph-informed models: Mann-Whitney p = {_fmt(mw)}. "
            f"Agree needs a significant positive ρ before, |ρ| < 0.2 and p ≥ {ALPHA} after with ≥ 4 cells and "
            f"≥ 20 points, and AWM showing the 'before' association too; disagree: a significant positive ρ after.")
    return {"verdict": v, "text": text}


def baseline_section(r: Results) -> str:
    a = r.where(row_kind="model", eval_set="adversarial", metric="persistence_ratio")
    a = a.mask(a["member"] >= 0)
    if not len(a):
        return "No model rows yet."
    lines = ["| obs | regime | σ | model | MSE / persistence MSE (median over seeds) | linear / persistence |",
             "|---|---|---|---|---|---|"]
    for (obs, regime, sigma, model), g in a.groups("obs", "regime", "sigma", "model"):
        lines.append(f"| {obs} | {regime} | {sigma:g} | {model} | {_fmt(np.nanmedian(g['value']))} | "
                     f"{_fmt(np.nanmedian(g['linear']))} |")
    return ("Adversarial set, every model beside the two baselines of the same training dataset "
            "(< 1 beats ŝ_{t+1} = s_t):\n\n" + "\n".join(lines))


def write_report(path: Path, *, plan: Plan, store: CellStore, results_path: Path, figures: dict[str, list[Path]],
                 runs: list[dict[str, Any]], command: str, extra_sections: list[tuple[str, str]] = ()) -> Path:
    from icwm_mj.io import atomic_write_text

    p = plan.profile
    r = Results.read(results_path)
    times = stage_times(plan, store)
    total_cells = sum(t["cells"] for t in times.values())
    done_cells = sum(t["done"] for t in times.values())
    wall = sum(x.get("wall_seconds", 0.0) for x in runs)
    complete = done_cells == total_cells
    per_run = ", ".join(f"{x.get('wall_seconds', 0) / 60:.1f} min" + (" (killed)" if x.get("killed") else "")
                        + (" (still running or interrupted: no end record; counted to its last sign of life)"
                           if x.get("open") else "") for x in runs)
    out = [f"# {p.env} — profile `{p.name}`", "",
           f"Command: `{command}`  ",
           f"Code: commit `{_git_commit()}`; {_versions()}  ",
           f"Status: **{'complete' if complete else 'PARTIAL'}** — {done_cells} of {total_cells} cells done.  ",
           f"Wall time: **{wall / 60:.1f} min** over {len(runs)} invocation(s) "
           f"({per_run}).",
           "", "## Plan", "",
           f"σ ∈ {list(p.sigmas)} (+ σ = 0 for {', '.join(p.sigma0_models) or '—'}); observation {list(p.obs)}; "
           f"agents {list(p.agents)}; regimes " + ", ".join(
               f"{g.name} (" + ", ".join(sorted({str(c.tags["transitions"])
                                                 for c in plan.select("dataset", kind="train", regime=g.name)}))
               + " transitions per dataset)" for g in p.regimes) +
           f"; models {list(p.models)}; K = {p.seeds} seeds per ensemble; discovery {list(p.algorithms)} "
           f"(models get the {p.model_mask} mask); {p.epochs} epochs ({p.epochs_by_model}); evaluation sets "
           f"{list(p.eval_sets)} of {p.eval_episodes} episodes.", "",
           "| stage | cells | done | failed | summed cell time (core-min) |", "|---|---|---|---|---|"]
    for s in STAGE_ORDER:
        if s in times:
            t = times[s]
            out.append(f"| {s} | {t['cells']} | {t['done']} | {t['failed']} | {t['seconds'] / 60:.1f} |")
    dom = max(times, key=lambda s: times[s]["seconds"]) if times else "?"
    out += ["", f"Dominant stage: **{dom}**.", ""]
    ds_lines = []
    for c in plan.select("dataset"):
        rec = store.done_record(c)
        if rec is not None:
            o = rec.get("outputs", {})
            ds_lines.append(f"| {c.label} | {c.config['expert_id']} | {o.get('transitions')} | "
                            f"`{str(o.get('sha256'))[:16]}` | `{c.key}` |")
    if ds_lines:
        out += ["<details><summary>Datasets (expert, transitions, data sha256, cell key)</summary>", "",
                "| dataset | expert | transitions | sha256 | cell |", "|---|---|---|---|---|", *ds_lines, "",
                "</details>", ""]
    fails = [(c, store.failure(c)) for c in plan.cells if not store.is_done(c) and store.failure(c)]
    out += ["## Failures", ""]
    if fails:
        out += [f"- `{c.stage}` {c.label} (`{c.key}`): {f['error']}" for c, f in fails[:50]]
        if len(fails) > 50:
            out.append(f"- ... and {len(fails) - 50} more")
    else:
        out.append("None.")
    sweep_models = [m for m in p.models]
    claims = [("C3 — graph error falls with σ", claim_c3(r)),
              ("C4 — adversarial error falls with σ; ICWM / R-ICWM lowest at high σ", claim_c4(r, sweep_models)),
              ("C5 — the graph–error association is σ's common cause (vanishes within σ cells; AWM shows it too)",
               claim_c5(r))]
    out += ["", "## Claims", "", "| claim | verdict |", "|---|---|"]
    out += [f"| {t} | **{c['verdict']}** |" for t, c in claims]
    if not complete:
        out += ["", "_The sweep is partial: the verdicts use only the finished cells._"]
    for t, c in claims:
        out += ["", f"### {t}", "", c["text"], "", f"Verdict: **{c['verdict']}**."]
    out += ["", "## Baselines", "", baseline_section(r)]
    for title, md in extra_sections:
        out += ["", f"## {title}", "", md]
    out += ["", "## Figures", ""]
    for name, paths in figures.items():
        for fp in paths:
            out.append(f"![{name}](figures/{Path(fp).name})")
    out += ["", "Every number and figure here is read from `results.parquet` (also `results.csv`).", ""]
    return atomic_write_text(path, "\n".join(out))
