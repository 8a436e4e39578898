"""``python -m icwm_mj.experts.evaluate --env ENV [--agents N] [--obs MODE] --episodes K --seed S [--kind KIND]``

Runs the expert on K fresh seeded episodes and prints ``success rate: X``, the mean return and
the mean episode length (success as defined in :mod:`icwm_mj.experts.score`).

``--table [--write PATH]`` instead scores the scripted expert and the MAPPO checkpoint (where
one exists) of every env / agent count / observation mode on the same seeds, prints a markdown
quality table, and optionally writes it as JSON (``assets/experts/index.json``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from icwm_mj.experts import KINDS, ExpertNotFoundError, checkpoint_manifest, checkpoint_tag, default_kind, load_expert
from icwm_mj.experts.score import evaluate_expert
from icwm_mj.io import atomic_write_text
from icwm_mj.settings import SETTINGS


def quality_table(episodes: int, seed: int) -> list[dict]:
    """One row per (env, n_agents, obs, kind) with the score over ``episodes`` seeded episodes."""
    rows = []
    for env, record in SETTINGS.items():
        counts = record.agent_counts
        for n in counts:
            for obs in record.obs_modes:
                n_arg = n if len(counts) > 1 else None
                for kind in ("scripted", "mappo"):
                    try:
                        expert = load_expert(env, n_agents=n_arg, obs=obs, kind=kind)
                    except ExpertNotFoundError:
                        continue
                    s = evaluate_expert(expert, env, n_agents=n_arg, obs=obs, episodes=episodes, seed=seed)
                    man = checkpoint_manifest(env, n_arg, obs) if kind == "mappo" else None
                    rows.append({"tag": checkpoint_tag(env, n_arg, obs), "env": env, "n_agents": n, "obs": obs,
                                 "kind": kind, "expert": expert.id, "seed": seed,
                                 "default": default_kind(env, n_arg, obs) == kind,
                                 "frames": man["frames"] if man else None, **s.to_dict()})
    return rows


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m icwm_mj.experts.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--env")
    p.add_argument("--table", action="store_true", help="score every env/agents/obs, scripted and MAPPO")
    p.add_argument("--write", type=Path, default=None, help="with --table: write the rows as JSON here")
    p.add_argument("--agents", type=int, default=None)
    p.add_argument("--obs", default="full")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kind", choices=KINDS, default="default")
    p.add_argument("--json", action="store_true", help="also print the score as one JSON line")
    a = p.parse_args(argv)
    if a.episodes < 1:
        p.error(f"--episodes {a.episodes}: must be >= 1")
    if a.seed < 0:
        p.error(f"--seed {a.seed}: must be >= 0")
    try:
        return _run(p, a)
    except (ValueError, LookupError, OSError, RuntimeError) as exc:   # one line, never a traceback
        print(f"error: {' '.join(str(exc).split())}", file=sys.stderr)
        return 1


def _run(p: argparse.ArgumentParser, a: argparse.Namespace) -> int:
    if a.table:
        rows = quality_table(a.episodes, a.seed)
        print("| tag | kind | default | success rate | mean return | mean length | steps to success | frames |")
        print("|---|---|---|---|---|---|---|---|")
        for r in rows:
            first = r["mean_steps_to_success"]
            print(f"| {r['tag']} | {r['kind']} | {'yes' if r['default'] else ''} | {r['success_rate']:.3f} | "
                  f"{r['mean_return']:.3f} | {r['mean_length']:.1f} | {'' if first is None else f'{first:.1f}'} | "
                  f"{r['frames'] or ''} |")
        if a.write is not None:
            atomic_write_text(a.write, json.dumps({"episodes": a.episodes, "seed": a.seed, "rows": rows}, indent=2))
        return 0
    if a.env is None:
        p.error("--env is required (or --table)")
    try:
        kind = default_kind(a.env, a.agents, a.obs) if a.kind == "default" else a.kind
        expert = load_expert(a.env, n_agents=a.agents, obs=a.obs, kind=kind)
    except (ValueError, LookupError) as e:
        p.error(str(e))
    score = evaluate_expert(expert, a.env, n_agents=a.agents, obs=a.obs, episodes=a.episodes, seed=a.seed)
    print(f"expert: {expert.id} (kind {kind})")
    print(f"success rate: {score.success_rate:.3f}")
    print(f"mean return: {score.mean_return:.4f}")
    print(f"mean episode length: {score.mean_length:.1f}")
    if score.mean_steps_to_success is not None:
        print(f"mean steps to success: {score.mean_steps_to_success:.1f}")
    if a.json:
        print(json.dumps({"expert": expert.id, "kind": kind, **score.to_dict()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
