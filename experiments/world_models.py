"""Issue 11's world-model table: do the models learn the physics better than a straight line?

For give_way and navigation (2 agents) at sigma in {0.5, 0.99}: 20,000 training transitions, a
held-out validation set of the same sigma (another seed), and the held-out evaluation sets
(adversarial, random sigma = 0.9). Trains AWM, ICWM with the ground-truth mask under the paper's
input gate, the matrix gate, the hard input gate, and a capacity-matched AWM (as many parameters as
the matrix gate), each as a K = 3 ensemble (member k is seed k), and prints one table with the
persistence and ridge baselines beside every row.

    python -m experiments.world_models data       # collect the datasets (runs/world_models/data)
    python -m experiments.world_models train      # train + evaluate, writes results/world_models/
    python -m experiments.world_models table      # print the table from the stored results

Every stage reuses finished work (datasets are verified by hash; trained cells are cached as JSON).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from icwm_mj.collect import CollectSpec, collect_to
from icwm_mj.experts import load_expert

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


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("stage", choices=("data", "train", "table"))
    ap.add_argument("--env", action="append", choices=ENVS, help="restrict to these envs (repeatable)")
    args = ap.parse_args()
    envs = tuple(args.env) if args.env else ENVS
    if args.stage == "data":
        for env, sets in collect_all(envs).items():
            for name, ds in sets.items():
                print(f"{env:<11} {name:<16} {ds.n_transitions:>7} transitions")


if __name__ == "__main__":
    main()
