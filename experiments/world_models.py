"""Issue 11's world-model table: do the models learn the physics better than a straight line?

For give_way and navigation (2 agents) at sigma in {0.5, 0.99}: 20,000 training transitions, a
held-out validation set of the same sigma (another seed), and the held-out evaluation sets
(adversarial, random sigma = 0.9). Trains AWM, ICWM with the ground-truth mask under the paper's
input gate, the matrix gate, the hard input gate, and a capacity-matched AWM (as many parameters as
the matrix gate), each as a K = 3 ensemble (member k is seed k), and prints one table with the
persistence and ridge baselines beside every row.

    python -m experiments.world_models data       # collect the datasets (runs/world_models/data)
    python -m experiments.world_models train      # train + evaluate, writes --out (runs/world_models)
    python -m experiments.world_models table --out results/world_models   # the committed table
    python -m experiments.world_models markov     # does give_way's hidden PID state matter? (measured)

Every stage reuses finished work (datasets are verified by hash; trained cells are cached as JSON).
"""

from __future__ import annotations

import argparse
import dataclasses
import hashlib
import json
import time
from pathlib import Path

import numpy as np

from icwm_mj.collect import CollectSpec, collect_to, load_dataset
from icwm_mj.evaluation.baselines import Ridge, persistence, persistence_normalized
from icwm_mj.evaluation.metrics import delta_variance, mse
from icwm_mj.experts import load_expert
from icwm_mj.io import atomic_write_text
from icwm_mj.models import ModelConfig, TrainConfig, Transitions, capacity_matched_width, make_model

ENVS = ("give_way", "navigation")
SIGMAS = (0.5, 0.99)
N_TRAIN = 20_000
N_VAL = 5_000
EVAL_EPISODES = 20
DATA = Path("runs/world_models/data")


def dataset_specs(env: str) -> dict[str, CollectSpec]:
    """Name -> spec of every dataset the table needs for ``env``."""
    specs: dict[str, CollectSpec] = {}
    for s in SIGMAS:
        specs[f"train-sigma{s:.2f}"] = CollectSpec(env, "train", sigma=s, transitions=N_TRAIN, seed=0)
        specs[f"val-sigma{s:.2f}"] = CollectSpec(env, "train", sigma=s, transitions=N_VAL, seed=1)
    specs["adversarial"] = CollectSpec(env, "adversarial", sigma=0.0, episodes=EVAL_EPISODES, seed=2,
                                       batch=EVAL_EPISODES)
    specs["random"] = CollectSpec(env, "random", sigma=0.9, episodes=EVAL_EPISODES, seed=2, batch=EVAL_EPISODES)
    return specs


def collect_all(envs: tuple[str, ...], root: Path = DATA) -> dict[str, dict]:
    """Collect (or reuse) every dataset of ``envs``; returns env -> name -> Dataset."""
    out: dict[str, dict] = {}
    for env in envs:
        expert = load_expert(env)
        out[env] = {name: collect_to(root / env / f"{name}.arrow", spec, expert, progress=False, overwrite=True)
                    for name, spec in dataset_specs(env).items()}
    return out


# ---------------------------------------------------------------------------------------- models
MODELS: dict[str, dict] = {
    # name: make_model kind, gate, mask (None / "gt"), width ("matrix": as many parameters as ICWM matrix)
    "AWM": {"kind": "awm", "gate": "input", "mask": None},
    "AWM, matrix-sized": {"kind": "awm", "gate": "input", "mask": None, "width": "matrix"},
    "ICWM input gate": {"kind": "icwm", "gate": "input", "mask": "gt"},
    "ICWM input gate, hard": {"kind": "icwm", "gate": "input_hard", "mask": "gt"},
    "ICWM matrix gate": {"kind": "icwm", "gate": "matrix", "mask": "gt"},
    "ICWM matrix gate, hard": {"kind": "icwm", "gate": "matrix_hard", "mask": "gt"},
}
EVAL_SETS = ("val", "adversarial", "random")
SEEDS = 3
OUT = Path("runs/world_models")   # --out results/world_models: the committed results
CELLS = Path("runs/world_models/cells")
GT_OPEN, GT_CLOSED = 1.0, 0.005


def data_digest(env: str, sigma: float, root: Path = DATA) -> str:
    """sha256 over the manifests of a cell's four datasets (they hold the data's own sha256 and the
    expert's id), so a cached cell is reused only for the very same data."""
    d = root / env
    names = (f"train-sigma{sigma:.2f}", f"val-sigma{sigma:.2f}", "adversarial", "random")
    return hashlib.sha256(b"".join((d / f"{n}.json").read_bytes() for n in names)).hexdigest()


def load_sets(env: str, sigma: float, root: Path = DATA) -> dict[str, Transitions]:
    """train / val / adversarial / random transitions of one (env, sigma) cell."""
    d = root / env
    return {"train": load_dataset(d / f"train-sigma{sigma:.2f}.arrow").transitions(),
            "val": load_dataset(d / f"val-sigma{sigma:.2f}.arrow").transitions(),
            "adversarial": load_dataset(d / "adversarial.arrow").transitions(),
            "random": load_dataset(d / "random.arrow").transitions()}


def gt_mask(env: str, data: Transitions) -> np.ndarray:
    """The ground-truth soft mask over (inputs, outputs): 1 on every edge the simulator shows in some
    sampled state (``possible``: collisions included), 0.005 elsewhere; cached as JSON."""
    path = Path("runs/world_models") / f"gt-{env}.json"
    if path.exists():
        d = json.loads(path.read_text())
    else:
        from icwm_mj.discovery.truth import ground_truth_graph
        g = ground_truth_graph(env)
        adj = getattr(g, "possible", g.adjacency)
        d = {"inputs": list(g.inputs), "outputs": list(g.outputs), "adjacency": np.asarray(adj, int).tolist()}
        atomic_write_text(path, json.dumps(d))
    rows, cols = {n: k for k, n in enumerate(d["inputs"])}, {n: k for k, n in enumerate(d["outputs"])}
    adj = np.asarray(d["adjacency"], bool)
    sub = adj[np.ix_([rows[n] for n in data.input_names], [cols[n] for n in data.state_names])]
    return np.where(sub, GT_OPEN, GT_CLOSED)


def set_errors(members: np.ndarray, data: Transitions) -> dict[str, list[float]]:
    """Per-member MSE, Δ_variance and persistence-normalized MSE on ``data``."""
    p = mse(persistence(data.states), data.next_states)
    return {"mse": [mse(m, data.next_states) for m in members],
            "delta_variance": [delta_variance(m, data.next_states) for m in members],
            "persistence_normalized": [persistence_normalized(mse(m, data.next_states), p) for m in members]}


def model_for(name: str, env: str, sets: dict[str, Transitions], train: TrainConfig) -> tuple:
    spec = MODELS[name]
    n_agents = 2
    mask = gt_mask(env, sets["train"]) if spec["mask"] == "gt" else None
    cfg = ModelConfig(n_agents=n_agents, gate=spec["gate"])
    if spec.get("width") == "matrix":
        probe = make_model("icwm", ModelConfig(n_agents=n_agents, gate="matrix"),
                           dataclasses.replace(train, epochs=1, progress=False))
        small = sets["train"].subset(np.arange(256))
        target = probe.fit(small, small, gt_mask(env, small)).n_params
        d_in = len(sets["train"].input_names)
        width = capacity_matched_width(target, d_in, len(probe.outputs), cfg.n_hidden_layers)
        cfg = dataclasses.replace(cfg, width=width)
    return make_model(spec["kind"], cfg, train), mask


def run_cell(env: str, sigma: float, name: str, train: TrainConfig, sets: dict[str, Transitions],
             tag: str = "") -> dict:
    """Train one model (a K = SEEDS ensemble; member k = seed k) and evaluate every member."""
    path = CELLS / f"{env}-sigma{sigma:.2f}-{name.replace(', ', '-').replace(' ', '_')}{'-' + tag if tag else ''}.json"
    key = {"env": env, "sigma": sigma, "model": name, "spec": MODELS[name], "train": dataclasses.asdict(train),
           "data": data_digest(env, sigma)}
    if path.exists():
        cached = json.loads(path.read_text())
        if cached.get("key") == key:
            return cached
    model, mask = model_for(name, env, sets, train)
    model.fit(sets["train"], sets["val"], mask)
    out = {"key": key, "env": env, "sigma": sigma, "model": name, "n_params": model.n_params,
           "width": model.config.hidden if not model.config.gate.startswith("matrix") else model.config.output_hidden,
           "best_epoch": model.record.best_epoch, "epochs_run": model.record.epochs_run,
           "stopped_early": model.record.stopped_early, "seconds": model.record.seconds,
           "val_curve": model.record.val_score, "train_curve": model.record.train_loss,
           "sets": {s: set_errors(model.predict_dataset_members(sets[s]), sets[s]) for s in EVAL_SETS}}
    model.save(Path("runs/world_models/models") / path.stem)
    atomic_write_text(path, json.dumps(out))
    return out


def baseline_cell(sets: dict[str, Transitions]) -> dict:
    ridge = Ridge().fit(sets["train"])
    out = {}
    for s in EVAL_SETS:
        data = sets[s]
        out[s] = {"persistence": set_errors(persistence(data.states)[None], data),
                  "ridge": set_errors(ridge.predict_dataset(data)[None], data)}
    return out


def train_all(envs: tuple[str, ...], sigmas: tuple[float, ...], models: tuple[str, ...], train: TrainConfig,
              tag: str = "") -> dict:
    results = {"train_config": dataclasses.asdict(train), "seeds": SEEDS, "cells": []}
    for env in envs:
        for sigma in sigmas:
            sets = load_sets(env, sigma)
            cell = {"env": env, "sigma": sigma, "n_train": sets["train"].n, "data": data_digest(env, sigma),
                    "expert": load_dataset(DATA / env / f"train-sigma{sigma:.2f}.arrow").manifest.get("expert_id"),
                    "n": {s: sets[s].n for s in EVAL_SETS}, "baselines": baseline_cell(sets), "models": {}}
            for name in models:
                t0 = time.time()
                cell["models"][name] = run_cell(env, sigma, name, train, sets, tag)
                r = cell["models"][name]
                print(f"[{env} σ={sigma}] {name:<24} params {r['n_params']:>6}  "
                      f"val {np.mean(r['sets']['val']['mse']):.3g}"
                      f"  adv {np.mean(r['sets']['adversarial']['mse']):.3g}  ({time.time() - t0:.0f} s)", flush=True)
            results["cells"].append(cell)
    return results


# ---------------------------------------------------------------------------------------- table
def _f(x: float) -> str:
    return f"{x:.2e}"


def _ms(v: list[float]) -> str:
    v = np.asarray(v)
    return _f(v.mean()) if len(v) == 1 else f"{_f(v.mean())} ± {v.std(ddof=1):.1e}"


def table(results: dict) -> str:
    """The README table: per (env, σ) the baselines and each model (mean ± sd over seeds)."""
    lines = [f"Training: {results['train_config']['epochs'] or 'paper default'} epochs budget, batch "
             f"{results['train_config']['batch_size']}, lr {results['train_config']['lr']}, patience "
             f"{results['train_config']['patience']}; {results['seeds']} seeds; MSE summed over state dims, "
             "mean ± sd over seeds; `/pers.` = MSE / MSE of persistence; `ok` = every seed's validation MSE "
             "<= the linear fit's and <= 0.1 x persistence's.", ""]
    head = ("| env, σ | model | params | best epoch | val MSE | val /pers. | val /linear | ok | adversarial MSE "
            "| adv. /pers. | random MSE | random /pers. |")
    lines += [head, "|" + "---|" * 12]
    for cell in results["cells"]:
        b = cell["baselines"]
        lin_val = b["val"]["ridge"]["mse"][0]
        pers_val = b["val"]["persistence"]["mse"][0]
        tag = f"{cell['env']}, {cell['sigma']}"
        for bname, label in (("persistence", "persistence (s' = s)"), ("ridge", "linear least squares")):
            e = b
            lines.append(f"| {tag} | {label} | {'-' if bname == 'persistence' else 'closed form'} | - "
                         f"| {_f(e['val'][bname]['mse'][0])} | {e['val'][bname]['persistence_normalized'][0]:.3f} "
                         f"| {e['val'][bname]['mse'][0] / lin_val:.2f} | | {_f(e['adversarial'][bname]['mse'][0])} "
                         f"| {e['adversarial'][bname]['persistence_normalized'][0]:.3f} "
                         f"| {_f(e['random'][bname]['mse'][0])} "
                         f"| {e['random'][bname]['persistence_normalized'][0]:.3f} |")
        for name, r in cell["models"].items():
            s = r["sets"]
            val = np.asarray(s["val"]["mse"])
            ok = bool(np.all(val <= lin_val) and np.all(val <= 0.1 * pers_val))
            lines.append(f"| {tag} | {name} | {r['n_params']} | {','.join(map(str, r['best_epoch']))} | {_ms(val)} "
                         f"| {np.mean(s['val']['persistence_normalized']):.3f} | {val.mean() / lin_val:.2f} "
                         f"| {'yes' if ok else 'NO'} | {_ms(s['adversarial']['mse'])} "
                         f"| {np.mean(s['adversarial']['persistence_normalized']):.3f} | {_ms(s['random']['mse'])} "
                         f"| {np.mean(s['random']['persistence_normalized']):.3f} |")
    return "\n".join(lines)


def comparisons(results: dict) -> str:
    """Out-of-distribution ratios: matrix gate vs the matrix-sized AWM, the input gates vs AWM."""
    pairs = [("ICWM matrix gate", "AWM, matrix-sized"), ("ICWM matrix gate, hard", "AWM, matrix-sized"),
             ("ICWM input gate", "AWM"), ("ICWM input gate, hard", "AWM")]
    lines = ["| env, σ | model / control | adversarial MSE ratio | random MSE ratio | val MSE ratio |",
             "|---|---|---|---|---|"]
    for cell in results["cells"]:
        m = cell["models"]
        for a, b in pairs:
            if a in m and b in m:
                r = {s: np.mean(m[a]["sets"][s]["mse"]) / np.mean(m[b]["sets"][s]["mse"]) for s in EVAL_SETS}
                lines.append(f"| {cell['env']}, {cell['sigma']} | {a} / {b} | {r['adversarial']:.3g} "
                             f"| {r['random']:.3g} | {r['val']:.3g} |")
    return "\n".join(lines)


# ---------------------------------------------------------------------------------------- give_way Markov check
def controller_rollout(sigma: float, seed: int, steps: int, batch: int = 64) -> tuple[Transitions, Transitions]:
    """give_way under the σ-mixture, recording the PID's hidden state (integrator, last error) before
    each step. Returns the transitions without it and with it appended to the inputs (as extra
    "action" columns, so the outputs are the same)."""
    from icwm_mj.collect.mixture import SigmaMixture
    from icwm_mj.envs.registry import make
    sim = make("give_way", batch=batch, seed=seed)
    mix = SigmaMixture(load_expert("give_way"), sigma, np.random.default_rng(seed + 100))
    obs = sim.observations(sim.state())
    s, a, s1, h = [], [], [], []
    for _ in range(steps):
        s.append(sim.state())
        u, _ = mix(obs, sim)
        h.append(np.concatenate([sim.pid_accum.reshape(batch, -1), sim.pid_prev.reshape(batch, -1)], axis=1))
        r = sim.step(u)
        obs = r.obs
        a.append(u.reshape(batch, -1))
        s1.append(r.state)
    flat = [np.stack(x, axis=1).reshape(batch * steps, -1) for x in (s, a, s1, h)]
    ids = np.repeat(np.arange(batch) + seed * batch, steps)
    names = sim.schema.names
    hidden = tuple(f"agent{i}.pid_{k}{c}" for k in ("integral", "error") for i in range(2) for c in "xy")
    plain = Transitions(flat[0], flat[1], flat[2], ids, names, sim.action_schema.names)
    full = Transitions(flat[0], np.c_[flat[1], flat[3]], flat[2], ids, names, sim.action_schema.names + hidden)
    return plain, full


def markov_check(train: TrainConfig) -> dict:
    """Does the PID's hidden state matter for (s, a) -> s'? Validation MSE of AWM (K seeds) and the
    linear fit with and without it among the inputs, at σ = 0.5 and 0.99 (20,000 / 5,120 rows)."""
    out = {}
    for sigma in SIGMAS:
        tr, va = controller_rollout(sigma, 1, N_TRAIN // 64 + 1), controller_rollout(sigma, 2, 80)
        row = {"persistence": mse(va[0].states, va[0].next_states)}
        for label, t, v in (("without", tr[0], va[0]), ("with", tr[1], va[1])):
            m = make_model("awm", ModelConfig(n_agents=2), train).fit(t, v)
            row[f"awm_{label}"] = [mse(p, v.next_states) for p in m.predict_dataset_members(v)]
            row[f"linear_{label}"] = mse(Ridge().fit(t).predict_dataset(v), v.next_states)
        out[f"{sigma}"] = row
        print(f"give_way σ={sigma}: AWM val MSE without the PID state {np.mean(row['awm_without']):.3g}, "
              f"with {np.mean(row['awm_with']):.3g}; linear {row['linear_without']:.3g} -> {row['linear_with']:.3g}",
              flush=True)
    return out


def markov_table(res: dict) -> str:
    lines = ["| give_way, σ | persistence | linear, s+a | linear, s+a+PID | AWM, s+a | AWM, s+a+PID |",
             "|---|---|---|---|---|---|"]
    for sigma, r in res.items():
        lines.append(f"| {sigma} | {_f(r['persistence'])} | {_f(r['linear_without'])} | {_f(r['linear_with'])} "
                     f"| {_ms(r['awm_without'])} | {_ms(r['awm_with'])} |")
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("data", "train", "table", "markov"))
    ap.add_argument("--env", action="append", choices=ENVS, help="restrict to these envs (repeatable)")
    ap.add_argument("--sigma", action="append", type=float, help="restrict to these sigmas (repeatable)")
    ap.add_argument("--model", action="append", choices=tuple(MODELS), help="restrict to these models")
    ap.add_argument("--epochs", type=int, default=None, help="epoch budget (default: the paper's 50)")
    ap.add_argument("--patience", type=int, default=TrainConfig().patience, help="early-stopping patience")
    ap.add_argument("--out", type=Path, default=OUT,
                    help=f"results-TAG.json / .md and markov.json (default {OUT}; results/world_models: committed)")
    ap.add_argument("--tag", default="", help="store as results-TAG.json (e.g. a longer budget beside the default)")
    args = ap.parse_args()
    envs = tuple(args.env) if args.env else ENVS
    sigmas = tuple(args.sigma) if args.sigma else SIGMAS
    models = tuple(args.model) if args.model else tuple(MODELS)
    if args.stage == "data":
        for env, sets in collect_all(envs).items():
            for name, ds in sets.items():
                print(f"{env:<11} {name:<16} {ds.n_transitions:>7} transitions")
        return
    train = TrainConfig(epochs=args.epochs, patience=args.patience, ensemble_size=SEEDS, seed=0,
                        progress=False, device="cpu")
    if args.stage == "markov":
        res = markov_check(train)
        atomic_write_text(args.out / "markov.json", json.dumps(res, indent=1))
        print(markov_table(res))
        return
    out = args.out / (f"results-{args.tag}.json" if args.tag else "results.json")
    if args.stage == "train":
        collect_all(envs)
        results = train_all(envs, sigmas, models, train, args.tag)
        atomic_write_text(out, json.dumps(results, indent=1))
    if not out.exists():
        raise SystemExit(f"experiments.world_models: --out {args.out}: no {out.name} (run the train stage, "
                         "or --out results/world_models for the committed one)")
    results = json.loads(out.read_text())
    text = table(results) + "\n\n" + comparisons(results) + "\n"
    atomic_write_text(out.with_suffix(".md"), text)
    print(text)


if __name__ == "__main__":
    main()
