"""Training throughput of every world model against this machine's matmul peak, on one thread.

Peak: the median GFLOP/s of a 512×512 float32 ``torch.mm`` and of a (5, 128, 64)×(5, 64, 64)
``torch.bmm`` (the ensemble's grouped layer shape), measured in this run and again beside each case
(the ratio uses the adjacent one; a fit under 10 s runs twice and the faster counts). Achieved: the usual
6 × parameters × sample passes / wall seconds (forward 2, backward 4 FLOPs per parameter and
sample; parameters of all K members, sample passes = training rows × epochs). The wall time is the
whole ``fit``: data standardization, shuffling, every validation pass, early-stopping bookkeeping.
R-ICWM unrolls its LSTM over ``lag`` steps, so its true count is higher than the formula's.
Data: a sparse random linear system the size of a 3-agent navigation state (54 states, 6 actions).

    python benchmarks/training_flops.py            # n = 20000, 3 epochs, K = 1 and 5
    python benchmarks/training_flops.py --quick    # n = 4000, 2 epochs, under a minute

The last line printed is one JSON object {"rows": [...]}; ``ratio`` = achieved / peak (bmm peak
for K > 1, mm peak for K = 1).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
import torch
from ensemble import synthetic  # benchmarks/ensemble.py: the script's folder is on sys.path

from icwm_mj.models import ModelConfig, TrainConfig, make_model


def peak_gflops(shape_a: tuple[int, ...], shape_b: tuple[int, ...], reps: int) -> float:
    a, b = torch.randn(*shape_a), torch.randn(*shape_b)
    op = torch.bmm if a.dim() == 3 else torch.mm
    flops = 2 * np.prod(shape_a) * shape_b[-1]
    for _ in range(3):
        op(a, b)
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(reps):
            op(a, b)
        times.append((time.perf_counter() - t0) / reps)
    return float(flops / statistics.median(times) / 1e9)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="reduced sizes, under a minute")
    args = ap.parse_args()
    torch.set_num_threads(1)
    n, epochs = (4000, 2) if args.quick else (20000, 3)
    d_s, d_a = 54, 6
    data = synthetic(n + n // 5, d_s, d_a, 0)
    train, val = data.subset(np.arange(n)), data.subset(np.arange(n, n + n // 5))
    mask = (np.random.default_rng(2).random((d_s + d_a, d_s)) < 0.4).astype(float)
    peak_mm = peak_gflops((512, 512), (512, 512), 20 if args.quick else 50)
    peak_bmm = peak_gflops((5, 128, 64), (5, 64, 64), 500 if args.quick else 2000)
    print(f"peak, 1 thread: mm 512² {peak_mm:.1f} GFLOP/s, bmm (5,128,64)x(5,64,64) {peak_bmm:.1f} GFLOP/s")
    cases = [("awm", "awm", ModelConfig(n_agents=3), None),
             ("icwm_input", "icwm", ModelConfig(n_agents=3), mask),
             ("icwm_matrix", "icwm", ModelConfig(n_agents=3, gate="matrix"), mask),
             ("ricwm_input", "ricwm", ModelConfig(n_agents=3, lag=2), mask),
             ("ricwm_matrix", "ricwm", ModelConfig(n_agents=3, lag=2, gate="matrix"), mask),
             ("cvae", "cvae", ModelConfig(n_agents=3), mask)]
    make_model("awm", ModelConfig(), TrainConfig(epochs=1, n_threads=1, device="cpu", progress=False)).fit(val, val)
    print(f"n={n}, epochs={epochs}, batch 128, d_s={d_s}, d_a={d_a}")
    print(f"{'case':<16}{'K':>3}{'params':>10}{'wall s':>9}{'GFLOP/s':>9}{'peak':>7}{'of peak':>9}")
    rows = []
    for k in (1, 5):
        for name, kind, cfg, m in cases:
            tcfg = TrainConfig(epochs=epochs, batch_size=128, patience=None, seed=0, ensemble_size=k, n_threads=1,
                               device="cpu", progress=False)
            # the peak is measured again beside each case, and a short fit runs twice (the faster
            # counts): on a shared machine the speed drifts by tens of percent within minutes
            peak = peak_gflops(*(((512, 512), (512, 512), 20) if k == 1 else ((5, 128, 64), (5, 64, 64), 500)))
            walls = []
            while not walls or (len(walls) < 2 and walls[0] < 10.0):
                t0 = time.perf_counter()
                model = make_model(kind, cfg, tcfg).fit(train, val, m)
                walls.append(time.perf_counter() - t0)
            wall = min(walls)
            params = model.n_params * k
            achieved = 6 * params * n * model.record.epochs_run / wall / 1e9
            print(f"{name:<16}{k:>3}{params:>10}{wall:>9.2f}{achieved:>9.2f}{peak:>7.1f}{achieved / peak:>8.1%}")
            rows.append({"name": f"train_gflops_{name}_K{k}", "ours": round(achieved, 3), "baseline": round(peak, 3),
                         "ratio": round(achieved / peak, 4), "unit": "GFLOP/s", "params": params,
                         "wall_s": round(wall, 3)})
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
