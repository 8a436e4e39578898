"""Collect D^N_sigma, the evaluation sets and the grid probes of one env; print the quality table.

    python -m icwm_mj.collect --env navigation --profile smoke
    python -m icwm_mj.collect --env give_way --profile paper --obs noisy --sigma 0.25 0.5
    python -m icwm_mj.collect --env navigation --agents 3 --profile paper --what train eval

Output: ``OUT/<env>[-n<N>]/<profile>/seed<S>/<obs>/{train-sigma0.50,biased_optimal,random,
adversarial,probe-pin0,...}.arrow`` + ``.json`` manifests, ``run.json`` (the run's config, written
first: the resolved :class:`CollectArgs`, whose fields are the flags) and ``quality.md`` /
``quality.csv``. Rerunning the same command reuses every finished,
verified dataset (resume); a different config in the same folder needs ``--overwrite``.
"""

from __future__ import annotations

import json
import sys
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Literal

from icwm_mj.cli import parse, usage_error
from icwm_mj.collect.datasets import PROFILES, SIGMAS, collect_to, eval_specs, train_specs
from icwm_mj.collect.probes import collect_probes
from icwm_mj.collect.quality import quality_table, to_csv, to_markdown
from icwm_mj.experts import KINDS as EXPERT_KINDS
from icwm_mj.experts import load_expert
from icwm_mj.io import atomic_write_text
from icwm_mj.settings import check_args, settings_for

WHAT = ("train", "eval", "probes")


def run_dir(out: Path, env: str, n_agents: int | None, profile: str, seed: int) -> Path:
    counts = settings_for(env).agent_counts
    tag = env if len(counts) == 1 else f"{env}-n{n_agents or counts[0]}"
    return out / tag / profile / f"seed{seed}"


@dataclass(frozen=True)
class CollectArgs:
    """Collect D^N_sigma, the evaluation sets and the grid probes of one env."""

    env: str
    """env name"""
    profile: Literal[tuple(PROFILES)] = "smoke"
    """size preset (icwm_mj.collect.datasets.PROFILES)"""
    agents: int | None = None
    """agent count (navigation: 2, 3 or 4; None: the env's default)"""
    obs: tuple[str, ...] | None = None
    """observation modes (None: all of the env's)"""
    sigma: tuple[float, ...] = SIGMAS
    """training sigmas"""
    what: tuple[Literal[WHAT], ...] = WHAT
    """what to collect"""
    seed: int = 0
    """base seed (>= 0)"""
    expert: Literal[EXPERT_KINDS] = "default"
    """expert kind for load_expert"""
    out: Path = Path("data/collect")
    """output root"""
    overwrite: bool = False
    """replace datasets of a different config"""
    progress: bool = True
    """show progress bars"""


PROG = "python -m icwm_mj.collect"


def main(argv: list[str] | None = None) -> int:
    args = parse(CollectArgs, argv, prog=PROG, description=__doc__.split("\n")[0])
    try:
        record = check_args(args.env, n_agents=args.agents)
        for m in args.obs or ():
            check_args(args.env, obs=m)
    except ValueError as e:
        usage_error(PROG, str(e))
    if args.seed < 0:
        usage_error(PROG, f"--seed {args.seed}: must be >= 0")
    args = replace(args, obs=tuple(args.obs or record.obs_modes))          # the resolved config
    prof = PROFILES[args.profile]
    root = run_dir(args.out, args.env, args.agents, args.profile, args.seed)
    plan = []                      # validate every argument (specs, experts) before writing anything
    try:
        for obs in args.obs:
            specs = []
            if "train" in args.what:
                specs += train_specs(args.env, prof, obs=obs, n_agents=args.agents, sigmas=tuple(args.sigma),
                                     seed=args.seed)
            if "eval" in args.what:
                specs += eval_specs(args.env, prof, obs=obs, n_agents=args.agents, seed=args.seed)
            plan.append((obs, load_expert(args.env, n_agents=args.agents, obs=obs, kind=args.expert), specs))
    except (ValueError, LookupError, OSError) as exc:
        usage_error(PROG, str(exc))
    try:
        return _run(args, prof, root, plan)
    except (ValueError, LookupError, OSError, RuntimeError) as exc:   # one line, never a traceback
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1


def _run(args: CollectArgs, prof, root: Path, plan: list) -> int:
    atomic_write_text(root / "run.json", json.dumps({k: (str(v) if isinstance(v, Path) else v)
                                                     for k, v in asdict(args).items()}, indent=1) + "\n")
    progress = args.progress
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
