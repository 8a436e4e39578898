"""Collection throughput (transitions per second, expert in the loop), ours vs a single-world loop.

Ours: :func:`icwm_mj.collect.datasets.collect` with B worlds stepping together (one mujoco.batch
call per substep, the expert and the sigma-mixture vectorised over worlds). Baseline: the plain
loop a user would write first: one world (B = 1), expert + sigma-mixture, step, record, reset on
done. Both at sigma = 0.5 with the env's default expert; runs are interleaved and the median of
``--repeats`` taken. ratio = ours / baseline (> 1: ours faster).

    python benchmarks/collect.py            # ~3 min
    python benchmarks/collect.py --quick    # < 1 min
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402
import torch  # noqa: E402

from icwm_mj.collect.datasets import CollectSpec, collect  # noqa: E402
from icwm_mj.collect.mixture import SigmaMixture  # noqa: E402
from icwm_mj.envs import make  # noqa: E402
from icwm_mj.experts import load_expert  # noqa: E402

CASES = (("navigation", 2), ("navigation", 4), ("give_way", 2), ("two_door", 2))


def baseline(env: str, n_agents: int, transitions: int, expert) -> float:
    """Transitions per second of a single-world collection loop."""
    sim = make(env, n_agents=n_agents, batch=1, seed=0)
    mix = SigmaMixture(expert, 0.5, np.random.default_rng(0))
    states, actions, rewards = [], [], []
    t0 = time.perf_counter()
    state = sim.reset()
    for _ in range(transitions):
        a, _ = mix(sim.observations(state), sim)
        res = sim.step(a)
        states.append(state[0].copy())
        actions.append(a[0].copy())
        rewards.append(res.reward[0].copy())
        state = sim.reset() if (res.terminated[0] or res.truncated[0]) else res.state
    return transitions / (time.perf_counter() - t0)


def ours(env: str, n_agents: int, transitions: int, expert, batch: int) -> float:
    spec = CollectSpec(env, "train", n_agents=n_agents, sigma=0.5, transitions=transitions, batch=batch)
    t0 = time.perf_counter()
    ds = collect(spec, expert, progress=False)
    assert ds.n_transitions == transitions
    return transitions / (time.perf_counter() - t0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--repeats", type=int, default=None)
    p.add_argument("--batch", type=int, default=64)
    args = p.parse_args()
    torch.set_num_threads(1)
    n_base, n_ours = (1_500, 6_000) if args.quick else (5_000, 40_000)
    repeats = args.repeats or (1 if args.quick else 3)
    rows = []
    print(f"{'case':<16}{'expert':<28}{'ours tr/s':>12}{'single tr/s':>13}{'ratio':>8}")
    for env, n in CASES:
        expert = load_expert(env, n_agents=n)
        ours(env, n, 500, expert, args.batch)                # warm-up (imports, model compile)
        b, o = [], []
        for _ in range(repeats):
            b.append(baseline(env, n, n_base, expert))
            o.append(ours(env, n, n_ours, expert, args.batch))
        rb, ro = statistics.median(b), statistics.median(o)
        name = f"{env}-n{n}" if env == "navigation" else env
        print(f"{name:<16}{expert.id[:27]:<28}{ro:>12,.0f}{rb:>13,.0f}{ro / rb:>8.1f}")
        rows.append({"name": f"collect throughput {name} (B={args.batch} vs B=1)", "ours": round(ro, 1),
                     "baseline": round(rb, 1), "ratio": round(ro / rb, 2), "unit": "transitions/s"})
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
