"""``uncertainty``: spine-and-cloud fits (C-VAE: its posterior) in vs out of distribution; claim C6."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from icwm_mj.analyses.common import (
    DEFAULT_OPTIONS,
    NAMES,
    VERSION,
    AnalysisOptions,
    analysis_settings,
    as_float,
    base_layout,
    eval_inputs,
    figure_lines,
    hidden_entries,
    in_range,
    md_table,
    model_cells,
    row_base,
    run_cached,
    section,
    verdict,
    write_csv,
    write_summary,
)
from icwm_mj.evaluation import uncertainty as un
from icwm_mj.sweep.report import fmt


def complete_prefix(data, n: int):
    """The shortest prefix of ``data`` (Transitions) that holds ``n`` complete rows (or all of it):
    contiguous, so a recurrent model keeps its history; the first ``n`` rows when none is hidden."""
    from icwm_mj.models.targets import complete_rows

    ends = np.flatnonzero(complete_rows(data))
    end = data.n if ends.size <= n else int(ends[n - 1]) + 1
    return data.subset(np.arange(end))


def uncertainty_cell(ctx, model):
    s = analysis_settings(ctx)
    evals = eval_inputs(ctx, model.tags["obs"], model.tags["agents"])
    ood = "adversarial" if "adversarial" in evals else sorted(evals)[0]
    config = {"n_id": s["n_id"], "n_ood": s["n_ood"], "n_draws": s["n_draws"], "epochs": s["cloud_epochs"],
              "max_fit": s["cloud_max_fit"], "val_fraction": model.config["val_fraction"], "ood_set": ood,
              "version": VERSION, **hidden_entries(model)}
    inputs = {"model": model.key, "train": model.inputs["train"], "ood": evals[ood]}
    base = row_base(model)

    def work(folder: Path, config: dict, ins: dict) -> list:
        import torch

        from icwm_mj.models import SpineCloud, TrainConfig, summarize_uncertainty, width_unit
        from icwm_mj.models.targets import complete_rows
        from icwm_mj.sweep import stages

        torch.set_num_threads(1)
        net = stages.load_cell_model(ins["model"])
        fit, val = stages.split_train_val(stages.load_cell_dataset(ins["train"]).transitions(), config["val_fraction"])
        # with an agent hidden at times, the fit and summaries run over complete rows (SpineCloud)
        fit_c = complete_prefix(fit, config["max_fit"])
        id_set = complete_prefix(val, config["n_id"])
        ood_set = complete_prefix(stages.load_cell_dataset(ins["ood"]).transitions(), config["n_ood"])
        if net.kind == "cvae":
            source, unit = net, width_unit(fit_c)
        else:
            source = SpineCloud(net, train=TrainConfig(epochs=config["epochs"], patience=5, seed=0, progress=False,
                                                       n_threads=1, device="cpu")).fit(fit_c, val)
            unit = None
        summ = summarize_uncertainty(source, id_set, ood_set, n_draws=config["n_draws"], unit=unit)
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
                 "value": d["inflation"], "n": int(complete_rows(id_set).sum())} for d in summ.rows()]

    rows, folder = run_cached(ctx, "uncertainty", config, inputs, work, label=f"cloud {model.label}",
                              tags=dict(model.tags))
    return rows, folder


def uncertainty(ctx, opts: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
    """Spine-and-cloud width per dimension in vs out of distribution, inflation vs σ, sorted profile."""
    from icwm_mj.viz.ood import cloud_scene_figure, uncertainty_figure

    regime = ctx.profile.regimes[0].name
    fits, table, scene_src = [], [], None
    names = None
    for m in model_cells(ctx, opts, regime=regime, agents=ctx.profile.agents[0]):
        if m.tags["sigma"] not in opts.uncertainty_sigmas:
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
    write_csv(ctx.results_dir / "uncertainty.csv", table)
    figs = []
    if fits:
        figs.append(uncertainty_figure(ctx.figures_dir / "uncertainty.png", fits, trend, profile,
                                       title=f"{ctx.env}: cloud widths in and out of distribution ({regime})").name)
    if scene_src is not None and names is not None:
        m, folder = scene_src
        z = np.load(folder / "scene.npz")
        layout = base_layout(ctx.env, m.tags["agents"])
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
    write_summary(ctx, "uncertainty", summary, opts)
    return summary


@section('uncertainty', 'Uncertainty (spine and cloud)')
def _section_uncertainty(ctx, s: dict) -> str:
    lines = [f"{s['n_fits']} spine-and-cloud fits (zuko NSF on the frozen spine's residuals; C-VAE: its own "
             "posterior), in-distribution transitions from each model's validation split, out-of-distribution from the "
             "adversarial set; width = std of the draws in units of the training target std, per physical dimension "
             "(derived rel.* columns left out), inflation = OOD / ID width."
             + (" With an agent hidden at times (partial observation), the cloud is fitted and its widths averaged on "
                "the complete rows (every variable that is ever observed is observed at t and t + 1), in the std of "
                "s_{t+1} over those rows; n_id / n_ood count complete rows." if "partial" in ctx.profile.obs else ""),
             ""]
    header = ["model", "fits", "ID width (IQR)", "OOD width (IQR)", "median inflation", "share > 1.5x (IQR)"]
    share = {r["model"]: r for r in s["share"]}
    body = [[NAMES.get(w["model"], w["model"]), w["n_fits"],
             f"{fmt(w['width_id'])} ({fmt(w['width_id_q25'])}–{fmt(w['width_id_q75'])})",
             f"{fmt(w['width_ood'])} ({fmt(w['width_ood_q25'])}–{fmt(w['width_ood_q75'])})",
             fmt(w["median_inflation"], 3),
             f"{fmt(share[w['model']]['median_share'], 2)} "
             f"({fmt(share[w['model']]['q25'], 2)}–{fmt(share[w['model']]['q75'], 2)})"]
            for w in s["widths"]]
    lines += [md_table(header, body), ""]
    t = {(r["model"], r["sigma"]): r for r in s["trend"]}
    icwm = [t[k] for k in sorted(t) if k[0] == "icwm"]
    if icwm:
        lines.append("- Paper: ICWM's inflation falls with σ, 3.1x (0.01) → 2.0x (0.5) → 1.0x (0.99). Ours: "
                     + ", ".join(f"{fmt(r['median'], 3)}x (σ={r['sigma']:g})" for r in icwm)
                     + f""": {verdict((icwm[0]['median'] > 1.5 and icwm[0]['median'] > icwm[-1]['median'])
                                       if len(icwm) > 1 else None)}"""
                     + (" (no inflation at the lowest σ: the OOD clouds are not wider than the ID ones)"
                        if icwm[0]['median'] <= 1.5 else "") + ".")
    if s.get("c6"):
        lines += ["", "**Claim C6** (paper: out of distribution the clouds widen, and the median share of dimensions "
                  "inflating > 1.5x is 14% for ICWM and 20% for AWM, ≤ 20%). Unit: one fit (one training dataset × "
                  "model); inflation > 1 by a one-sided Wilcoxon signed-rank test of each fit's log median "
                  "inflation; agree needs p < 0.05 and a share ≤ 20%, so clouds that do not widen fail it; with "
                  f"fewer than {un.MIN_FITS} fits no test runs and the verdict is inconclusive whatever the share.", "",
                  md_table(["model", "fits (n)", "median inflation", "p (inflates)", "p (narrows)",
                             "share > 1.5x", "C6"],
                            [[NAMES.get(c["model"], c["model"]), c["n_fits"], fmt(c["median_inflation"], 3),
                              fmt(c["p_inflates"]), fmt(c["p_narrows"]), fmt(c["median_share"], 2),
                              f"**{c['verdict']}**"] for c in s["c6"]]), ""]
    wt = {w["model"]: w for w in s["widths"]}
    if "cvae" in wt:
        c = wt["cvae"]
        lines.append("- Paper: C-VAE saturated, width ≈ 0.9 in and out (median inflation 0.98); regressors 0.04–0.05 "
                     f"ID, 0.10–0.11 OOD. Ours: C-VAE {fmt(c['width_id'])} / {fmt(c['width_ood'])} (inflation "
                     f"{fmt(c['median_inflation'], 3)}): {verdict(in_range(c['median_inflation'], 0.8, 1.2))} on the "
                     f"ratio, {verdict(as_float(c['width_id']) > 0.5)} on saturation (width ≈ 0.9).")
    to = s.get("trend_per_obs", {})
    if ctx.env == "give_way" and to:
        med = {o: (float(np.median([r["median"] for r in v if r["model"] in ("icwm", "awm", "ricwm")])) if v
                   else float("nan"))
               for o, v in to.items()}
        if "full" in med and "noisy" in med:
            lines.append("- Paper: give_way full-observation fits inflate 4–7x while noisy ones stay at 1. Ours "
                         f"(median over regressors and σ): full {fmt(med['full'], 3)}x, noisy "
                         f"{fmt(med['noisy'], 3)}x: {verdict(med['full'] > 1.5 and med['noisy'] < med['full'])}.")
    captions = {"uncertainty.png": "(a) mean cloud width per model in (light) and out of distribution (full colour); "
                                   "(b) inflation against training σ, median and IQR; (c) per-dimension inflation "
                                   "sorted in decreasing order on a common rank scale, median and IQR over fits (1.5x "
                                   "dotted).",
                "uncertainty-scene.png": "spine + cloud draws of each agent's next position over the scene for one "
                                         "in-distribution (green) and one out-of-distribution (red) transition; the "
                                         "agents are drawn at s_t, + marks the true s_{t+1}."}
    lines += figure_lines(s.get("figures", []), captions)
    return "\n".join(lines)
