"""``mask-ablation``: ICWM and R-ICWM retrained under the ground-truth, corrupted and dense masks beside
the sweep's discovered-mask models (same data, config and seeds); the matrix gate too."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from icwm_mj.analyses.common import (
    DEFAULT_OPTIONS,
    VERSION,
    AnalysisOptions,
    as_float,
    eval_inputs,
    figure_lines,
    hidden_entries,
    in_range,
    md_table,
    missing_of,
    model_cells,
    row_base,
    run_cached,
    section,
    verdict,
    write_csv,
    write_summary,
)
from icwm_mj.evaluation import ablation as abl
from icwm_mj.sweep.report import fmt

ABLATION_MODELS = ("icwm", "icwm_matrix", "ricwm")
"""The models the mask ablation retrains under each mask (R-ICWM with the matrix gate costs ~4x ICWM per
training, measured on give_way: 69 s vs 10-20 s, so it is left out of the three retrained arms)."""


def _truth_mask(truth, dataset, like):
    """The ground truth's ``typical`` graph as a world-model mask over the full inputs: a derived
    input (``rel.*``, goal offsets, lidar) takes the truth's own row, measured by intervening on
    it (the simulator never reads one, so it is closed), not its sources'."""
    from icwm_mj.discovery import LaggedMask
    from icwm_mj.discovery.view import discovery_view, expand_mask

    view = discovery_view(dataset.schema, dataset.action_schema, thrust=False)   # the truth's inputs

    def mask(inputs):
        adj = np.asarray(truth.sub("typical", inputs, view.state_names), bool)
        return LaggedMask.from_p_values(inputs, view.state_names, np.where(adj, 0.0, 1.0), like.alpha, like.kappa,
                                        like.eps, lag=1)             # binary = adj (0 <= α < 1)

    return expand_mask(mask(view.names), view, mask(view.tested))


def ablation_cell(ctx, model, arm: str, gate: str, seed: int = 0):
    """Train (arms ground_truth / corrupted / dense, or reuse the sweep's model for discovered with
    the input gate) and evaluate on the evaluation sets; rows of relative error per member."""
    evals = eval_inputs(ctx, model.tags["obs"], model.tags["agents"])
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
    config.update(hidden_entries(model))
    tags = {**model.tags, "arm": arm, "gate": gate}
    base = row_base(model)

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
        missing = missing_of(config)     # with hidden values: over the observed entries
        seed0 = net.train_config.seed
        for name, path in ins.items():
            if name in ("train", "mask", "truth", "model"):
                continue
            test = stages.load_cell_dataset(path).transitions()
            members = net.predict_members(test.states, test.actions, net.history_for(test))
            pers = delta_variance(persistence(test.states), test.next_states, missing, test.states)
            lin = delta_variance(ridge.predict_dataset(test), test.next_states, missing, test.states)
            for k in range(members.shape[0]):
                rows.append({**base, "mask": config["arm"], "gate": config["gate"], "arch": config["kind"],
                             "eval_set": name, "member": k, "seed": seed0 + k, "metric": "ablation_rel_error",
                             "value": delta_variance(members[k], test.next_states, missing, test.states),
                             "persistence": pers, "linear": lin,
                             "n": int(test.n), "open_share": abl.open_share(gate_vec)})
        return rows

    rows, _ = run_cached(ctx, "mask-ablation", config, inputs, work, label=f"ablation {arm}/{gate} {model.label}",
                         tags=tags)
    return [{**r, "env": ctx.env, "rel_error": r["value"]} for r in rows]


def mask_ablation(ctx, opts: AnalysisOptions = DEFAULT_OPTIONS) -> dict:
    """Ground truth / discovered / corrupted / dense masks x ICWM and R-ICWM x σ x members."""
    from icwm_mj.viz.ood import ablation_figure

    regime = ctx.profile.regimes[0].name
    all_rows = []
    swept_matrix = "icwm_matrix" in ctx.profile.models
    for m in model_cells(ctx, opts, regime=regime):
        if m.tags["model"] not in ABLATION_MODELS or m.tags["sigma"] == 0.0 or "mask" not in m.inputs:
            continue
        if opts.ablation_sigmas is not None and m.tags["sigma"] not in opts.ablation_sigmas:
            continue
        gate = m.config["model_config"].get("gate", "input")
        for arm in abl.MASKS:
            all_rows += ablation_cell(ctx, m, arm, gate)
        if (not swept_matrix and m.tags["model"] == "icwm" and m.tags["obs"] == ctx.profile.obs[0]
                and m.tags["sigma"] in opts.matrix_sigmas):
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
    write_csv(ctx.results_dir / "mask-ablation.csv", groups + [{**g, "gate": "matrix"} for g in matrix_groups])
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
    write_summary(ctx, "mask-ablation", summary, opts)
    return summary


@section('mask-ablation', 'Causal-mask ablation')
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
    lines += [md_table(header, body), ""]
    for g in s["groups"]:
        cost, p = as_float(g["corruption_cost"]), as_float(g["p_corrupted_vs_discovered"])
        direction = None if p > 0.05 else (cost > 1)
        size = in_range(cost, 1.14, 1.48)
        lines.append(f"- {g['env']}/{g['obs']}: paper: corruption costs 1.14–1.48x in five groups (p ≤ 3e-4), "
                     f"give_way/full marginal (p = 0.10). Ours: {fmt(cost, 3)}x (95% CI {fmt(g['cost_ci_low'], 3)}–"
                     f"{fmt(g['cost_ci_high'], 3)}), p = {fmt(p, 2)}: direction {verdict(direction)}, size "
                     f"{verdict(size)}.")
        lines.append(f"  Ordering GT ≤ discovered ≤ corrupted: {verdict(bool(g['ordering_holds']))} "
                     f"(medians {fmt(g['median_ground_truth'])} / {fmt(g['median_discovered'])} / "
                     f"{fmt(g['median_corrupted'])}); corrupted worse than dense (paper: every group): "
                     f"""{verdict(None if as_float(g['p_corrupted_vs_dense']) > 0.05
                                   else as_float(g['median_corrupted']) > as_float(g['median_dense']))} """
                     f"(dense {fmt(g['median_dense'])}, p = {fmt(g['p_corrupted_vs_dense'], 2)}).")
        if ctx.env == "give_way":
            lines.append(f"  Paper: in give_way ground truth matches discovered. Ours GT / discovered = "
                         f"{fmt(g['gt_over_discovered'], 3)} (p = {fmt(g['p_gt_vs_discovered'], 2)}): "
                         f"""{verdict(as_float(g['p_gt_vs_discovered']) > 0.05
                                       or abs(as_float(g['gt_over_discovered']) - 1) < 0.1)}.""")
    if s.get("open_share"):
        os_ = s["open_share"]
        lines.append("- Share of open input gates (≥ 0.5): " + ", ".join(f"{k} {fmt(v, 2)}" for k, v in os_.items())
                     + " (paper: PCMCI keeps 94% of give_way's inputs open).")
    for k, (rho, p) in s.get("sigma_trend", {}).items():
        lines.append(f"- Corruption cost vs σ ({k}): Spearman ρ = {fmt(rho, 2)} (p = {fmt(p, 2)}); paper: rises with "
                     "σ in five of six groups: "
                     f"{verdict(None if not math.isfinite(as_float(p)) or as_float(p) > 0.05 else as_float(rho) > 0)}.")
    mg = {g["obs"]: g for g in s.get("matrix_groups", [])}
    ig = {g["obs"]: g for g in s["groups"]}
    for obs, g in mg.items():
        if obs in ig:
            lines.append(f"- Matrix gate ({obs}): ordering GT ≤ disc ≤ corr "
                         f"{'holds' if g['ordering_holds'] else 'does not hold'} (input gate: "
                         f"{'holds' if ig[obs]['ordering_holds'] else 'does not hold'}); corruption cost "
                         f"{fmt(g['corruption_cost'], 3)}x vs {fmt(ig[obs]['corruption_cost'], 3)}x with the input "
                         "gate.")
    lines += figure_lines(s.get("figures", []),
                           "(a) each mask's relative error over the discovered mask's on the same (obs, architecture, "
                           "σ, seed, evaluation set), boxes per architecture, log scale (1 = discovered); (b) the "
                           "paired corrupted / discovered ratio against training σ, median and IQR.")
    return "\n".join(lines)
