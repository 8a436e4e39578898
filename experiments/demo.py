"""``make demo``: a small end-to-end run of the ICWM pipeline on one env (minutes on 2 cores).

Scene -> expert -> sigma-mixture datasets -> ground-truth graph -> PCMCI+ -> soft mask ->
world models (AWM, ICWM with the paper's input gate and with the matrix gate) -> errors on the
held-out random and adversarial sets. Writes ``runs/demo/<env>/``: datasets, graphs (JSON +
heatmaps), ``results.csv`` and ``report.md``. The full pipeline is ``python -m experiments.run``.
"""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from icwm_mj.collect import CollectSpec, collect_to
from icwm_mj.discovery import auroc, average_precision, lagged_mask, pcmciplus
from icwm_mj.envs.ground_truth import ground_truth_graph
from icwm_mj.evaluation.metrics import delta_variance, mse
from icwm_mj.experts import load_expert
from icwm_mj.io import atomic_write_text
from icwm_mj.models import AWM, ICWM, ModelConfig, TrainConfig
from icwm_mj.viz.graphs import save_adjacency


def discover(episodes: list[np.ndarray], names: list[str], inputs: list[str], outputs: list[str]):
    """PCMCI+ (ParCorr, tau_max 1) on the non-constant columns; p = 1 for the constant ones."""
    pooled = np.concatenate(episodes)
    keep = [k for k in range(len(names)) if np.ptp(pooled[:, k]) > 0]
    res = pcmciplus([e[:, keep] for e in episodes], tau_max=1, pc_alpha=0.1, alpha_level=0.005,
                    var_names=[names[k] for k in keep], progress=False)
    full = np.ones((len(names), len(names), 2))
    full[np.ix_(keep, keep, [0, 1])] = res["p_matrix"]
    return lagged_mask({"var_names": names, "p_matrix": full, "alpha_level": 0.005}, inputs, outputs)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--env", default="navigation", choices=("navigation", "give_way", "two_door"))
    ap.add_argument("--transitions", type=int, default=6000, help="training transitions per sigma")
    ap.add_argument("--epochs", type=int, default=20)
    ap.add_argument("--out", default="runs/demo")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    out = Path(args.out) / args.env
    t0 = time.time()
    expert = load_expert(args.env)
    print(f"[demo] {args.env}: expert {expert.id}")

    data = {}
    for name, spec in {
        "train_sigma0.50": CollectSpec(args.env, "train", sigma=0.5, transitions=args.transitions,
                                       seed=args.seed, batch=32),
        "random": CollectSpec(args.env, "random", sigma=0.9, episodes=8, max_steps=150, seed=args.seed, batch=8),
        "adversarial": CollectSpec(args.env, "adversarial", sigma=0.0, episodes=8, max_steps=150,
                                   seed=args.seed, batch=8),
    }.items():
        data[name] = collect_to(out / "data" / f"{name}.arrow", spec, expert, overwrite=True)
    train = data["train_sigma0.50"]
    state_names, action_names = list(train.schema.names), list(train.action_schema.names)
    inputs = state_names + action_names

    truth = ground_truth_graph(args.env, n_worlds=64, rounds=3, seed=args.seed)
    truth.save(out / "graphs" / "ground_truth.json")
    save_adjacency(out / "graphs" / "ground_truth.png", truth.adjacency, truth.inputs, truth.outputs,
                   title=f"{args.env}: ground truth")

    episodes, names = train.pcmci_episodes()
    mask = discover(episodes, names, inputs, state_names)
    save_adjacency(out / "graphs" / "soft_mask.png", mask.soft, mask.inputs, mask.outputs,
                   title=f"{args.env}: PCMCI+ soft mask (sigma=0.5)")
    true_adj = truth.adjacency.astype(float)
    scores = {"auroc": auroc(mask.soft, true_adj), "average_precision": average_precision(mask.soft, true_adj)}
    print(f"[demo] PCMCI+ soft mask vs ground truth: AUROC {scores['auroc']:.3f}, AP {scores['average_precision']:.3f}")

    tr = train.transitions()
    ids = np.unique(tr.episode_ids)
    cut = ids[int(0.8 * len(ids))]
    fit, val = tr.subset(np.nonzero(tr.episode_ids < cut)[0]), tr.subset(np.nonzero(tr.episode_ids >= cut)[0])
    n_agents = train.manifest["layout"]["n_agents"]
    tcfg = TrainConfig(epochs=args.epochs, seed=args.seed, progress=False)
    models = {
        "AWM": AWM(ModelConfig(n_agents=n_agents), tcfg).fit(fit, val),
        "ICWM (input gate)": ICWM(ModelConfig(n_agents=n_agents), tcfg).fit(fit, val, mask=mask.gate),
        "ICWM (matrix gate)": ICWM(ModelConfig(n_agents=n_agents, gate="matrix"), tcfg).fit(fit, val, mask=mask.soft),
    }
    rows = []
    for set_name in ("random", "adversarial"):
        test = data[set_name].transitions()
        for model_name, model in models.items():
            pred = model.predict(test.states, test.actions)
            rows.append({"model": model_name, "eval_set": set_name, "mse": mse(pred, test.next_states),
                         "delta_variance": delta_variance(pred, test.next_states), "n": len(test.states)})
            print(f"[demo] {set_name:12s} {model_name:20s} MSE {rows[-1]['mse']:.5f}  "
                  f"Δ_var {rows[-1]['delta_variance']:.4f}")
    out.mkdir(parents=True, exist_ok=True)
    with open(out / "results.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)
    lines = [f"# icwm-mj demo: {args.env}", "", f"Expert: `{expert.id}`; {args.transitions} training transitions "
             f"at sigma = 0.5; {args.epochs} epochs; seed {args.seed}; {time.time() - t0:.0f} s.", "",
             f"PCMCI+ soft mask vs the simulator's ground-truth graph: AUROC {scores['auroc']:.3f}, "
             f"average precision {scores['average_precision']:.3f}.", "",
             "| model | eval set | MSE | Δ_variance |", "|---|---|---|---|"]
    lines += [f"| {r['model']} | {r['eval_set']} | {r['mse']:.5f} | {r['delta_variance']:.4f} |" for r in rows]
    lines += ["", "![ground truth](graphs/ground_truth.png) ![soft mask](graphs/soft_mask.png)", ""]
    atomic_write_text(out / "report.md", "\n".join(lines))
    print(f"[demo] wrote {out}/report.md in {time.time() - t0:.0f} s")


if __name__ == "__main__":
    main()
