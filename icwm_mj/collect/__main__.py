"""Collect D^N_sigma, the evaluation sets and the grid probes of one env; print the quality table.

    python -m icwm_mj.collect --env navigation --profile smoke
    python -m icwm_mj.collect --env give_way --profile paper --obs noisy --sigma 0.25 0.5
    python -m icwm_mj.collect --env navigation --agents 3 --profile paper --what train eval

Output: ``OUT/<env>[-n<N>]/<profile>/seed<S>/<obs>/{train-sigma0.50,biased_optimal,random,
adversarial,probe-pin0,...}.arrow`` + ``.json`` manifests, ``run.json`` (the run's config, written
first) and ``quality.md`` / ``quality.csv``. Rerunning the same command reuses every finished,
verified dataset (resume); a different config in the same folder needs ``--overwrite``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from icwm_mj.collect.datasets import PROFILES, SIGMAS, collect_to, eval_specs, train_specs
from icwm_mj.collect.probes import collect_probes
from icwm_mj.collect.quality import quality_table, to_csv, to_markdown
from icwm_mj.envs.registry import AGENT_COUNTS, ENVS
from icwm_mj.experts import KINDS as EXPERT_KINDS
from icwm_mj.experts import load_expert
from icwm_mj.io import atomic_write_text

WHAT = ("train", "eval", "probes")


def run_dir(out: Path, env: str, n_agents: int | None, profile: str, seed: int) -> Path:
    tag = env if len(AGENT_COUNTS[env]) == 1 else f"{env}-n{n_agents or AGENT_COUNTS[env][0]}"
    return out / tag / profile / f"seed{seed}"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m icwm_mj.collect", description=__doc__.split("\n")[0])
    p.add_argument("--env", required=True, choices=sorted(ENVS))
    p.add_argument("--profile", default="smoke", choices=sorted(PROFILES))
    p.add_argument("--agents", type=int, default=None, help="agent count (navigation: 2, 3 or 4)")
    p.add_argument("--obs", nargs="+", default=None, help="observation modes (default: all of the env's)")
    p.add_argument("--sigma", nargs="+", type=float, default=list(SIGMAS), help="training sigmas")
    p.add_argument("--what", nargs="+", default=list(WHAT), choices=WHAT)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--expert", default="default", choices=EXPERT_KINDS, help="expert kind for load_expert")
    p.add_argument("--out", type=Path, default=Path("data/collect"))
    p.add_argument("--overwrite", action="store_true", help="replace datasets of a different config")
    p.add_argument("--no-progress", action="store_true")
    args = p.parse_args(argv)
    if args.agents is not None and args.agents not in AGENT_COUNTS[args.env]:
        p.error(f"--agents {args.agents}: env {args.env} supports {AGENT_COUNTS[args.env]}")
    modes = args.obs or list(ENVS[args.env].obs_modes)
    for m in modes:
        if m not in ENVS[args.env].obs_modes:
            p.error(f"--obs {m}: env {args.env} supports {ENVS[args.env].obs_modes}")
    if args.seed < 0:
        p.error(f"--seed {args.seed}: must be >= 0")
    prof = PROFILES[args.profile]
    root = run_dir(args.out, args.env, args.agents, args.profile, args.seed)
    plan = []                      # validate every argument (specs, experts) before writing anything
    try:
        for obs in modes:
            specs = []
            if "train" in args.what:
                specs += train_specs(args.env, prof, obs=obs, n_agents=args.agents, sigmas=tuple(args.sigma),
                                     seed=args.seed)
            if "eval" in args.what:
                specs += eval_specs(args.env, prof, obs=obs, n_agents=args.agents, seed=args.seed)
            plan.append((obs, load_expert(args.env, n_agents=args.agents, obs=obs, kind=args.expert), specs))
    except (ValueError, LookupError, OSError) as exc:
        p.error(" ".join(str(exc).split()))
    try:
        return _run(args, prof, root, plan)
    except (ValueError, LookupError, OSError, RuntimeError) as exc:   # one line, never a traceback
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1


def _run(args: argparse.Namespace, prof, root: Path, plan: list) -> int:
    atomic_write_text(root / "run.json", json.dumps({k: (str(v) if isinstance(v, Path) else v)
                                                     for k, v in vars(args).items()}, indent=1) + "\n")
    progress = not args.no_progress
    datasets = []
    for obs, expert, specs in plan:
        for spec in specs:
            path = root / obs / f"{spec.stem}.arrow"
            ds = collect_to(path, spec, expert, progress=progress, overwrite=args.overwrite)
            datasets.append(ds)
            print(f"{path}: {ds.n_transitions} transitions, {ds.n_episodes} episodes, "
                  f"sha256 {ds.manifest['sha256'][:12]}", file=sys.stderr)
        if "probes" in args.what:
            for path in collect_probes(args.env, root / obs, obs=obs, n_agents=args.agents,
                                       per_cell=prof.probe_per_cell, coarsen=prof.probe_coarsen,
                                       seed=args.seed, progress=progress):
                print(f"{path}: grid probe", file=sys.stderr)
    if datasets:
        rows = quality_table(datasets)
        atomic_write_text(root / "quality.csv", to_csv(rows))
        table = to_markdown(rows)
        atomic_write_text(root / "quality.md", table)
        print(table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
