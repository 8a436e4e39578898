"""``python -m icwm_mj.experts.evaluate --env ENV [--agents N] [--obs MODE] --episodes K --seed S [--kind KIND]``

Runs the expert on K fresh seeded episodes and prints ``success rate: X``, the mean return and
the mean episode length (success as defined in :mod:`icwm_mj.experts.score`).
"""

from __future__ import annotations

import argparse
import json

from icwm_mj.experts import KINDS, default_kind, load_expert
from icwm_mj.experts.score import evaluate_expert


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m icwm_mj.experts.evaluate", description=__doc__.splitlines()[0])
    p.add_argument("--env", required=True)
    p.add_argument("--agents", type=int, default=None)
    p.add_argument("--obs", default="full")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--kind", choices=KINDS, default="default")
    p.add_argument("--json", action="store_true", help="also print the score as one JSON line")
    a = p.parse_args(argv)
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
    if a.json:
        print(json.dumps({"expert": expert.id, "kind": kind, **score.to_dict()}))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
