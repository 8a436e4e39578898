"""Ensemble training: K world models in one batched pass vs K fits one after another.

Ours: ``TrainConfig(ensemble_size=K)`` (grouped matmuls, member k seeded with seed + k).
Baseline: K separate fits with ``ensemble_size=1`` and seeds seed, ..., seed + K - 1 (same code path,
same mini-batches, same initial weights). Both run interleaved in the same process with the same
thread count; times are medians over rounds. The final validation MSE of every member is compared
between the two (they should agree within float noise, since each member sees the same batches).

    python benchmarks/ensemble.py            # full: n = 20000, 5 epochs, 3 rounds
    python benchmarks/ensemble.py --quick    # reduced, under a minute

The last line printed is one JSON object {"rows": [...]}; ratio > 1 means ours is better.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch

from icwm_mj.models import ModelConfig, TrainConfig, Transitions, make_model


def synthetic(n: int, d_s: int, d_a: int, seed: int) -> Transitions:
    """A sparse random linear system with navigation-like sizes: ``(n, d_s)`` states, ``(n, d_a)`` actions."""
    rng = np.random.default_rng(seed)
    a_mat = np.where(rng.random((d_s, d_s)) < 0.15, rng.normal(0, 0.3, (d_s, d_s)), 0.0) + 0.5 * np.eye(d_s)
    b_mat = np.where(rng.random((d_a, d_s)) < 0.3, rng.normal(0, 0.5, (d_a, d_s)), 0.0)
    s, a = rng.normal(size=(n, d_s)), rng.uniform(-1, 1, (n, d_a))
    nxt = s @ a_mat + a @ b_mat + 0.05 * rng.normal(size=(n, d_s))
    return Transitions(s, a, nxt, np.arange(n) // 100, tuple(f"s{i}" for i in range(d_s)),
                       tuple(f"u{i}" for i in range(d_a)))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes, under a minute")
    ap.add_argument("--members", type=int, default=5, help="ensemble size K")
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads for both (1: intra-op threads only slow these small nets down)")
    ap.add_argument("--device", default="auto", help="auto | cpu | cuda")
    args = ap.parse_args()
    n, epochs, rounds = (4000, 2, 1) if args.quick else (20000, 3, 3)
    d_s, d_a, k = 36, 4, args.members
    torch.set_num_threads(args.threads)
    data = synthetic(n + n // 5, d_s, d_a, 0)
    train, val = data.subset(np.arange(n)), data.subset(np.arange(n, n + n // 5))
    mask = (np.random.default_rng(2).random((d_s + d_a, d_s)) < 0.4).astype(float)
    cases = [("icwm_input", "icwm", ModelConfig(n_agents=2), mask, 256),
             ("icwm_input", "icwm", ModelConfig(n_agents=2), mask, 64),
             ("icwm_matrix", "icwm", ModelConfig(n_agents=2, gate="matrix"), mask, 256),
             ("ricwm_input", "ricwm", ModelConfig(n_agents=2, lag=2), mask, 256),
             ("cvae_input", "cvae", ModelConfig(n_agents=2), mask, 256)]
    if args.quick:
        cases = cases[:3]
    rows, device = [], None
    warm = TrainConfig(epochs=1, n_threads=args.threads, device=args.device, progress=False)
    make_model("awm", ModelConfig(), warm).fit(val, val)  # one-time torch imports/allocations, untimed
    print(f"K={k}, n={n}, d_s={d_s}, d_a={d_a}, epochs={epochs}, threads={args.threads}, rounds={rounds}")
    print(f"{'case':<18}{'batched s':>11}{'sequential s':>14}{'speed-up':>10}{'max |Δval|/val':>16}")
    for case, kind, cfg, m, batch in cases:
        name = f"{case}_B{batch}"
        ours_t, base_t = [], []
        for _ in range(rounds):
            tcfg = TrainConfig(epochs=epochs, batch_size=batch, seed=0, n_threads=args.threads, device=args.device,
                               progress=False)
            t0 = time.perf_counter()
            singles = [make_model(kind, cfg, TrainConfig(**{**tcfg.__dict__, "seed": j})).fit(train, val, m)
                       for j in range(k)]
            base_t.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            ens = make_model(kind, cfg, TrainConfig(**{**tcfg.__dict__, "ensemble_size": k})).fit(train, val, m)
            ours_t.append(time.perf_counter() - t0)
            device = ens.device
        ens_val = np.array(ens.record.val_score[-1])
        seq_val = np.array([s.record.val_score[-1][0] for s in singles])
        rel = float(np.max(np.abs(ens_val - seq_val) / seq_val))
        o, b = statistics.median(ours_t), statistics.median(base_t)
        print(f"{name:<18}{o:>11.2f}{b:>14.2f}{b / o:>9.2f}x{rel:>16.2e}")
        rows.append({"name": f"train_{name}_K{k}", "ours": round(o, 4), "baseline": round(b, 4),
                     "ratio": round(b / o, 3), "unit": "s"})
        rows.append({"name": f"val_mse_{name}_K{k}", "ours": float(ens_val.mean()), "baseline": float(seq_val.mean()),
                     "ratio": round(float(seq_val.mean() / ens_val.mean()), 4), "unit": "standardized MSE"})
    print(f"device: {device}")
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
