"""``report.md`` of a sweep: what ran, how long each stage took, failures, and the paper's claims
C3 / C4 / C5 tested on the results table, each with its numbers, its test and a verdict
(agree / disagree / inconclusive) that never claims more than the numbers show.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from icwm_mj.evaluation.paper import PAPER
from icwm_mj.sweep.cells import CellStore
from icwm_mj.sweep.plan import Plan
from icwm_mj.sweep.results import Results
from icwm_mj.sweep.stages import STAGE_ORDER
from icwm_mj.sweep.stats import common_cause, dataset_units, paired_wilcoxon, stratified_spearman, verdict

ALPHA = 0.05


def fmt(x: Any, nd: int = 3) -> str:
    """``x`` to ``nd`` significant digits, positional from 1e-4 to 1e5 (0.000999, 0.00128, 38000),
    scientific outside; "–" for None / NaN. :func:`uniform_tables` then gives each table column
    one format."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "–"
    if not np.isfinite(v):
        return "–"
    if v != 0 and (abs(v) < 1e-4 or abs(v) >= 1e5):
        return f"{v:.{max(1, nd - 1)}e}"
    return np.format_float_positional(v, precision=nd, unique=True, fractional=False, trim="-")


_NUMBER = re.compile(r"^(\*\*)?(-?\d+(\.\d+)?(e[-+]\d+)?)(\*\*)?$")


def uniform_tables(markdown: str) -> str:
    """Every markdown table column whose numbers mix positional and scientific notation gets
    scientific throughout (same significant digits), so one column never shows ``9.99e-04`` beside
    ``0.001``. Cells that are not a bare (optionally bold) number are left alone."""
    lines = markdown.split("\n")
    i = 0
    while i < len(lines):
        if not lines[i].startswith("|"):
            i += 1
            continue
        j = i
        while j < len(lines) and lines[j].startswith("|"):
            j += 1
        rows = [lines[k].strip().strip("|").split("|") for k in range(i, j)]
        width = max(len(r) for r in rows)
        for col in range(width):
            cells = [(k, m) for k, r in enumerate(rows) if col < len(r)
                     and (m := _NUMBER.match(r[col].strip()))]
            sci = [m for _, m in cells if m.group(4)]
            fixed = [m for _, m in cells if not m.group(4) and m.group(3)]
            if sci and fixed:
                for k, m in cells:
                    if m.group(3) or m.group(4):
                        v = float(m.group(2))
                        b = m.group(1) or ""
                        rows[k][col] = f" {b}{v:.2e}{b} "
        lines[i:j] = ["|" + "|".join(r) + "|" for r in rows]
        i = j
    return "\n".join(lines)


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
TRUTHS = (("typical", "normalized_spectral"), ("definite", "normalized_spectral_definite"),
          ("possible", "normalized_spectral_possible"), ("stratified", "normalized_spectral_stratified"))
"""The readings of the ground truth C3 is scored against: edges acting in ≥ half of the states (typical),
with the entries acting in fewer left out (definite), every edge that ever acted (possible), and by regime
(stratified: the free-motion edges required, those typical only under contact or at a wall left out)."""
MASKED = ("icwm", "icwm_matrix", "ricwm", "ricwm_matrix")


def _combine(verdicts: list[str]) -> str:
    """One verdict from several independent parts: all equal -> that; any disagree -> disagree; else
    inconclusive."""
    vs = [v for v in verdicts if v != "out of reach"] or verdicts
    if not vs:
        return "inconclusive"
    if len(set(vs)) == 1:
        return vs[0]
    return "disagree" if "disagree" in vs else "inconclusive"


def claim_c3(r: Results) -> dict[str, Any]:
    """Graph error falls with σ: per algorithm and truth reading, one point per dataset (σ > 0), the
    within-(obs, regime, agents) Spearman pooled, σ shuffled within groups."""
    lines = ["| algorithm | truth | graph error at each σ (median over replicates) | pooled ρ(σ, error) | p | "
             "n datasets / groups | verdict | paper ρ |", "|---|---|---|---|---|---|---|---|"]
    verdicts, out = {}, {}
    for alg in r.where(row_kind="discovery").unique("mask"):
        for truth, metric in TRUTHS:
            d = r.where(row_kind="discovery", metric=metric, mask=alg)
            d = d.mask((d["sigma"] > 0) & np.isfinite(d["value"]))
            if len(d) < 3:
                continue
            res = stratified_spearman(d["sigma"], d["value"], list(zip(d["obs"], d["regime"], d["agents"])))
            v = verdict(res.rho, res.p, -1)
            if truth == "typical":
                verdicts[alg] = v
            out[(alg, truth)] = {"rho": res.rho, "p": res.p, "n": res.n}
            sig = sorted(set(d["sigma"]))
            vals = ", ".join(f"{x:g}: {fmt(np.median(d.where(sigma=x)['value']))}" for x in sig)
            lines.append(f"| {alg} | {truth} | {vals} | {fmt(res.rho, 2)} | {fmt(res.p)} | {res.n} / {res.groups} | "
                         f"{v} | {PAPER['c3_rho']} (all envs) |")
    if not verdicts:
        return {"verdict": "inconclusive", "text": "no discovery rows at σ > 0."}
    v = _combine(list(verdicts.values()))
    text = ("Unit: one training dataset (replicates are independent collection seeds); PC and PCMCI+ are tested "
            "separately (two algorithms on one dataset are not two units). Statistic: Spearman ρ of σ and the "
            "normalized spectral distance to the ground truth within (obs, regime, agents) groups, pooled as the "
            "n-weighted mean, permutation p (σ shuffled within groups). Expected ρ < 0. The verdict per algorithm "
            "is read on the `typical` truth; `definite`, `possible` and `stratified` (by regime: free-motion edges "
            "required, edges typical only at walls or contacts optional) are beside it, so a rare real mechanism "
            "neither counts as an error nor hides one.\n\n" + "\n".join(lines))
    tests = {f"{a}/{t}": x for (a, t), x in out.items()}
    return {"verdict": v, "text": text, "per_algorithm": verdicts, "tests": tests}


def _reach(units: list[dict]) -> tuple[bool, float]:
    """(in reach, median MSE / persistence MSE) of a group of units: a trend is read only where the
    models beat both trivial baselines of the same data, ŝ_{t+1} = s_t and the linear fit (median
    MSE below each)."""
    ratio = float(np.nanmedian([u["ratio"] for u in units])) if units else float("nan")
    lin = float(np.nanmedian([u["linear_ratio"] for u in units])) if units else float("nan")
    beats_linear = not np.isfinite(lin) or ratio < lin      # no linear baseline recorded: persistence only
    return bool(np.isfinite(ratio) and ratio < 1.0 and beats_linear), ratio


def _groups(units: list[dict], *keys: str) -> dict[tuple, list[dict]]:
    out: dict[tuple, list[dict]] = {}
    for u in units:
        out.setdefault(tuple(u[k] for k in keys), []).append(u)
    return dict(sorted(out.items(), key=lambda kv: tuple(str(x) for x in kv[0])))


def claim_c4(r: Results, sweep_models: list[str], eval_set: str = "adversarial") -> dict[str, Any]:
    units = [u for u in dataset_units(r, eval_set=eval_set) if u["sigma"] > 0 and u["model"] in sweep_models
             and np.isfinite(u["value"])]
    if len(units) < 3:
        return {"verdict": "inconclusive", "text": f"no {eval_set} model rows at σ > 0."}
    # groups are per agent count too; the column is shown only where the table holds several counts
    many = len({u["agents"] for u in units}) > 1
    key = "(obs, regime, agents, model)" if many else "(obs, regime, model)"
    cols = ["obs", "regime", *(["agents"] if many else []), "model", "Δ_var at lowest σ", "at highest σ",
            "MSE / persistence (median)", "linear / persistence", "ρ(σ, Δ_var)", "n", "in reach"]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    reach_units, out_of_reach = [], []
    groups = _groups(units, "obs", "regime", "agents", "model")
    for (obs, regime, agents, model), g in groups.items():
        ok, ratio = _reach(g)
        sig = sorted({u["sigma"] for u in g})
        lo = np.median([u["value"] for u in g if u["sigma"] == sig[0]])
        hi = np.median([u["value"] for u in g if u["sigma"] == sig[-1]])
        one = stratified_spearman([u["sigma"] for u in g], [u["value"] for u in g], [0] * len(g))
        lin = float(np.nanmedian([u["linear_ratio"] for u in g]))
        cells = [obs, regime, *([agents] if many else []), model, fmt(lo), fmt(hi), fmt(ratio), fmt(lin),
                 fmt(one.rho, 2), one.n, "yes" if ok else "no"]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
        (reach_units if ok else out_of_reach).extend(g if ok else [(obs, regime, model, ratio)])
    n_groups = len(groups)
    if reach_units:
        res = stratified_spearman([u["sigma"] for u in reach_units], [u["value"] for u in reach_units],
                                  [(u["obs"], u["regime"], u["agents"], u["model"]) for u in reach_units])
        v1 = verdict(res.rho, res.p, -1)
        stat = (f"pooled ρ = {fmt(res.rho, 2)}, permutation p = {fmt(res.p)}, n = {res.n} datasets × models in "
                f"{res.groups} groups")
    else:
        v1, stat = "out of reach", "no group beats persistence and the linear fit"
    worst = max((x[3] for x in out_of_reach), default=float("nan"))
    lost = (f" (their models lose to ŝ_{{t+1}} = s_t, up to {fmt(worst, 3)}× its MSE, or to the linear fit), so "
            "their σ trend is not read" if out_of_reach else "")
    part1 = (f"**(a) {eval_set} error falls with σ.** Unit: one (training dataset, model), its ensemble members "
             f"averaged. Baselines first: a {key} group enters the test only if its median MSE is "
             f"below both persistence's and the linear fit's on this set; {len(out_of_reach)} of {n_groups} groups "
             f"are out of reach{lost}. "
             f"Within-group "
             f"Spearman of σ and Δ_variance over the groups in reach: {stat}. Expected ρ < 0. Verdict (a): "
             f"**{v1}**.\n\n" + "\n".join(lines))
    # (b) the masked models against AWM at the highest σ, paired by dataset
    top = max(u["sigma"] for u in units)
    h = [u for u in units if u["sigma"] == top]
    by = {(u["dataset"], u["model"]): u for u in h}
    ok_top, ratio_top = _reach(h)
    rows_b, best_lines, wins, n_groups_b = [], [], 0, 0
    tests = {}
    for m in [m for m in MASKED if m in sweep_models]:
        pairs = [(by[(d, m)]["value"], by[(d, "awm")]["value"]) for d, mm in by if mm == m and (d, "awm") in by]
        t = paired_wilcoxon([a for a, _ in pairs], [b for _, b in pairs])
        tests[m] = t
        rows_b.append(f"| {m} | {fmt(t.ratio, 3)} | {fmt(t.p)} | {t.n} |" + (" identical in every pair |"
                                                                                   if t.identical else " |"))
    for (obs, regime), g in _groups(h, "obs", "regime").items():
        med = {m: float(np.median([u["value"] for u in g if u["model"] == m])) for m in sweep_models
               if any(u["model"] == m for u in g)}
        if not med:
            continue
        n_groups_b += 1
        best = min(med, key=med.get)
        wins += best in MASKED
        best_lines.append(f"{obs}/{regime}: best {best} (" + ", ".join(
            f"{m} {fmt(v)}" for m, v in sorted(med.items(), key=lambda kv: kv[1])) + ")")
    t_icwm = tests.get("icwm")
    if not ok_top:
        v2 = "out of reach"
    elif t_icwm is not None and np.isfinite(t_icwm.p) and t_icwm.p < ALPHA and t_icwm.ratio < 1 \
            and wins == n_groups_b:
        v2 = "agree"
    elif t_icwm is not None and np.isfinite(t_icwm.p) and t_icwm.p < ALPHA and t_icwm.ratio > 1:
        v2 = "disagree"
    else:
        v2 = "inconclusive"
    part2 = (f"**(b) ICWM / R-ICWM lowest at high σ (σ = {top:g}).** At this σ the models' median MSE is "
             f"{fmt(ratio_top, 3)}× persistence's, the linear fit's "
             f"{fmt(np.nanmedian([u['linear_ratio'] for u in h]), 3)}× "
             f"({'in reach' if ok_top else 'out of reach: not read'}). A masked "
             f"model has the lowest median {eval_set} Δ_variance in {wins} of {n_groups_b} (obs, regime) groups: "
             + "; ".join(best_lines) + ". Each masked model against AWM trained on the same dataset (unit: dataset, "
             "members averaged; two-sided Wilcoxon signed-rank on log ratios):\n\n"
             "| model | median ratio to AWM | p | n datasets | |\n|---|---|---|---|---|\n" + "\n".join(rows_b) +
             f"\n\nVerdict (b): **{v2}** (agree needs the models in reach, ICWM significantly below AWM and a masked "
             f"model best in every group).")
    overall = v1 if v1 == v2 else _combine([v1, v2])
    return {"verdict": overall, "text": part1 + "\n\n" + part2, "parts": {"a": v1, "b": v2}}


def claim_c5(r: Results, eval_set: str = "adversarial") -> dict[str, Any]:
    """The graph-error association is σ's common cause: per model, Spearman(graph error of the training
    dataset's PCMCI+ graph, the model's error), one point per dataset; 'before' within (obs, regime,
    agents) pooling σ, 'after' within (obs, regime, agents, σ), i.e. across replicates only."""
    rows = common_cause(r, eval_set=eval_set)
    if not rows:
        return {"verdict": "inconclusive", "text": f"no {eval_set} rows with a graph error."}
    lines = ["| model | ρ before (σ pooled) | p | n | ρ after (within σ, across replicates) | p | n / cells | "
             "MSE / persistence | in reach |", "|---|---|---|---|---|---|---|---|---|"]
    table = {}
    for row in rows:
        before, after = row["before"], row["after"]
        ok, ratio = _reach(row["units"])
        table[row["model"]] = {"before": before, "after": after, "reach": ok, "ratio": ratio}
        lines.append(f"| {row['model']} | {fmt(before.rho, 2)} | {fmt(before.p)} | {before.n} | "
                     f"{fmt(after.rho, 2)} | {fmt(after.p)} | {after.n} / {after.groups} | {fmt(ratio, 3)} | "
                     f"{'yes' if ok else 'no'} |")
    allrow, awm = table["all"], table.get("awm")
    before, after = allrow["before"], allrow["after"]
    enough = after.groups >= 4 and after.n >= 20
    if not allrow["reach"]:
        v = "out of reach"
    elif (before.p < ALPHA and before.rho > 0 and enough and after.p >= ALPHA and abs(after.rho) < 0.2
            and awm is not None and awm["before"].p < ALPHA and awm["before"].rho > 0):
        v = "agree"
    elif enough and after.p < ALPHA and after.rho > 0:
        v = "disagree"
    else:
        v = "inconclusive"
    text = (f"Unit: one (training dataset, model) on the {eval_set} set, members averaged; the graph error is the "
            "normalized spectral distance of the dataset's PCMCI+ graph (AWM never sees it: the placebo). 'Before' "
            "pools σ within (obs, regime, agents, model); 'after' fixes σ too, so only the independent replicates "
            "of one cell vary (the paper's cell: env, observation, σ, architecture; its pooled values +0.59 before, "
            "-0.01 after, AWM +0.69). Pooled within-cell ρ with a within-cell permutation p.\n\n" + "\n".join(lines) +
            f"\n\nAgree needs the models to beat persistence and the linear fit on this set, a significant positive ρ "
            f"before, |ρ| < 0.2 "
            f"and p ≥ {ALPHA} after with ≥ 4 cells and ≥ 20 units, and AWM showing the 'before' association too; "
            "disagree: a significant positive ρ after.")
    return {"verdict": v, "text": text}


def mask_section(plan: Plan, store: CellStore) -> str:
    """Which inputs each mask closes: the vector gate (Γ's max over outputs < 0.5, i.e. p > α for every
    output) of PCMCI+ and PC per σ, counted over replicates, beside the ground truth's (no typical edge into
    any output); and the matrix gate's open share."""
    from icwm_mj.sweep.stages import load_cell_mask, load_cell_truth

    lines = ["| obs | σ | mask | inputs closed by the vector gate (replicates closing it / all) | entries open |",
             "|---|---|---|---|---|"]
    for t in plan.select("truth"):
        if not store.is_done(t):
            continue
        truth = load_cell_truth(store.path(t))
        obs = t.tags["obs"]
        discs = [c for c in plan.select("discovery", obs=obs, agents=t.tags["agents"]) if store.is_done(c)]
        if not discs:
            continue
        like = load_cell_mask(store.path(discs[0]))
        outs = [o for o in like.outputs if o in truth.outputs]
        gt = truth.sub("typical", [i for i in like.inputs if i in truth.inputs], outs)
        gt_closed = [i for i, row in zip([i for i in like.inputs if i in truth.inputs], gt) if not row.any()]
        lines.append(f"| {obs} | all | ground truth | {', '.join(gt_closed) or '—'} | {gt.mean():.0%} |")
        for sigma in sorted({c.tags["sigma"] for c in discs}):
            for alg in sorted({c.tags["algorithm"] for c in discs}):
                cells = [c for c in discs if c.tags["sigma"] == sigma and c.tags["algorithm"] == alg]
                masks = [load_cell_mask(store.path(c)) for c in cells]
                count: dict[str, int] = {}
                for m in masks:
                    for name, g in zip(m.inputs, m.gate):
                        if g < 0.5:
                            count[name] = count.get(name, 0) + 1
                opened = np.mean([np.mean(np.asarray(m.soft) >= 0.5) for m in masks])
                closed = ", ".join(f"{n} ({k}/{len(masks)})" for n, k in sorted(count.items())) or "—"
                lines.append(f"| {obs} | {sigma:g} | {alg} | {closed} | {opened:.0%} |")
    if len(lines) == 2:
        return "No finished discovery cells yet."
    return ("A derived input (`rel.*`, goal offsets, lidar) is gated by its own test given the whole physical view "
            "(`docs/claims.md`); the ground truth measures it by intervention.\n\n" + "\n".join(lines))


def baseline_section(r: Results) -> str:
    """Every evaluation set: the models' median MSE / persistence MSE per σ beside the linear fit's."""
    out = []
    for es in r.where(row_kind="model").unique("eval_set"):
        units = dataset_units(r, eval_set=es)
        if not units:
            continue
        lines = [f"**{es}** (unit: dataset, members averaged; < 1 beats ŝ_{{t+1}} = s_t)", "",
                 "| obs | regime | σ | model | MSE / persistence (median) | linear / persistence | n datasets |",
                 "|---|---|---|---|---|---|---|"]
        for (obs, regime, sigma, model), g in _groups(units, "obs", "regime", "sigma", "model").items():
            lines.append(f"| {obs} | {regime} | {sigma:g} | {model} | {fmt(np.nanmedian([u['ratio'] for u in g]))} | "
                         f"{fmt(np.nanmedian([u['linear_ratio'] for u in g]))} | {len(g)} |")
        out.append("\n".join(lines))
    return "\n\n".join(out) if out else "No model rows yet."


def coverage_section(r: Results) -> str:
    """Median standardized distance from each evaluation state to its nearest training state, per σ."""
    c = r.where(row_kind="coverage", metric="nn_distance_median")
    if not len(c):
        return "No coverage rows (baseline cells of this version) yet."
    sets = c.unique("eval_set")
    lines = ["Distance from each evaluation state to its nearest training state, over the physical state columns "
             "standardized by the training sd (median over the set's states; median over replicates). A set the "
             "training data do not reach is where a world model extrapolates.", "",
             "| obs | regime | σ | " + " | ".join(sets) + " |", "|---|---|---|" + "---|" * len(sets)]
    for (obs, regime, sigma), g in c.groups("obs", "regime", "sigma"):
        vals = [fmt(np.median(g.where(eval_set=es)["value"])) if len(g.where(eval_set=es)) else "–" for es in sets]
        lines.append(f"| {obs} | {regime} | {sigma:g} | " + " | ".join(vals) + " |")
    return "\n".join(lines)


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
    commit = _git_commit()
    per_run = ", ".join(f"{x.get('wall_seconds', 0) / 60:.1f} min"
                        + (f" at `{x['commit']}`" if x.get("commit") else " (commit unrecorded)")
                        + (" (killed)" if x.get("killed") else "")
                        + (" (still running or interrupted: no end record; counted to its last sign of life)"
                           if x.get("open") else "") for x in runs)
    smoke = p.name == "smoke" or p.epochs < 10
    out = [f"# {p.env} — profile `{p.name}`", ""]
    if smoke:
        out += [f"> **Smoke run: not a finding.** {p.epochs} epochs on tiny datasets: these numbers exercise the "
                "pipeline end to end and say nothing about the paper's claims; read the verdicts below as a format "
                "check. The paper-size results are under `results/ENV/`.", ""]
    out += [
           f"Command: `{command}`  ",
           f"Code: commit `{commit}`; {_versions()}"
           + ("" if {x.get("commit") for x in runs} <= {commit} else
              " — **its cells were computed by invocations at other or unrecorded commits** (below)") + "  ",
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
    out += ["", "## Claims", "",
            f"Replicates: {len(p.replicate_ids)} independent training datasets per (obs, regime, σ)"
            + (f" (replicates {', '.join(map(str, p.replicate_ids))} of {p.replicates})" if p.use_replicates else "")
            + f"; K = {p.seeds} "
            "ensemble member(s) each, averaged into one unit per dataset.", "", "| claim | verdict |", "|---|---|"]
    out += [f"| {t} | **{c['verdict']}** |" for t, c in claims]
    if not complete:
        out += ["", "_The sweep is partial: the verdicts use only the finished cells._"]
    for t, c in claims:
        out += ["", f"### {t}", "", c["text"], "", f"Verdict: **{c['verdict']}**."]
    out += ["", "## Masks", "", mask_section(plan, store), "", "## Baselines", "", baseline_section(r),
            "", "## Coverage", "", coverage_section(r)]
    for title, md in extra_sections:
        out += ["", f"## {title}", "", md]
    out += ["", "## Figures", ""]
    for name, paths in figures.items():
        for fp in paths:
            out.append(f"![{name}](figures/{Path(fp).name})")
    out += ["", "Every number and figure here is read from `results.parquet` (also `results.csv`).", ""]
    return atomic_write_text(path, uniform_tables("\n".join(out)))
