"""two_door's discovery view with and without world-frame thrust (issue 27).

``python -m experiments.heading_view [--transitions 84000] [--seeds 0,1,2,3,4] [--out FILE]``
collects (or reuses, under ``data/discovery/two_door/issue27``) D_σ at σ = 0.99, full
observation, for each collection seed, runs PCMCI+ with the env's settings on the raw view
(``thrust=False``) and on the physical view (the default: ``agent{i}.fx/fy = forward · (cos,
sin)(yaw)``, folded back into forward and yaw), and prints one JSON row per seed and view: typical
and definite SHD / AUROC (definite with the untestable variables left out, and ``*_all`` with
them in), the edges of forward, yaw and the thrust columns, and wall times. ``--out`` appends the
rows to a JSONL file (default: none; nothing tracked is written).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path


def _opened(mask, name: str) -> list[str]:
    """The outputs whose gate from input ``name`` is open in ``mask`` (binary)."""
    return [o for o, b in zip(mask.outputs, mask.binary[mask.inputs.index(name)]) if b]


def main(argv: list[str] | None = None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--transitions", type=int, default=84_000)
    ap.add_argument("--seeds", default="0,1,2,3,4", help="collection seeds, comma-separated")
    ap.add_argument("--out", type=Path, default=None, help="append the rows to this JSONL file")
    args = ap.parse_args(argv)

    from icwm_mj.collect.datasets import CollectSpec, collect_to
    from icwm_mj.discovery.study import discover_dataset, mask_scores
    from icwm_mj.discovery.truth import ground_truth_graph
    from icwm_mj.experts import load_expert
    from icwm_mj.settings import settings_for

    n = args.transitions
    expert = load_expert("two_door", obs="full")
    truth = ground_truth_graph("two_door", obs="full", expert=expert, progress=False)
    base = settings_for("two_door").discovery
    setting = {"env": "two_door", "obs": "full", "n_agents": 2}
    for seed in (int(s) for s in args.seeds.split(",")):
        t0 = time.perf_counter()
        spec = CollectSpec("two_door", "train", "full", None, 0.99, transitions=n, seed=seed, batch=64)
        path = Path(f"data/discovery/two_door/issue27/full/seed{seed}/{spec.stem}-n{n}.arrow")
        ds = collect_to(path, spec, expert, progress=False)
        collect_s = time.perf_counter() - t0
        for view, thrust in (("raw", False), ("physical", True)):
            t1 = time.perf_counter()
            d = discover_dataset(ds, "pcmciplus", dataclasses.replace(base, thrust=thrust))
            discover_s = time.perf_counter() - t1
            s = mask_scores(d.view_mask, truth, untestable=d.untestable, **setting)
            every = mask_scores(d.view_mask, truth, **setting)

            row = {"seed": seed, "view": view, "transitions": ds.n_transitions, "episodes": ds.n_episodes,
                   "collect_s": round(collect_s, 1), "discover_s": round(discover_s, 2),
                   "untestable": d.untestable, "dropped": d.result["dropped"],
                   **{k: s[k] for k in ("shd", "shd_definite", "auroc", "auroc_definite", "true_edges",
                                        "found_edges", "atypical_entries", "untestable_entries", "untestable_edges",
                                        "shd_acting", "auroc_acting", "subresolution_entries") if k in s},
                   "shd_definite_all": every["shd_definite"], "auroc_definite_all": every["auroc_definite"],
                   "edges": {a: _opened(d.view_mask, a) for a in ("agent0.forward", "agent0.yaw",
                                                                  "agent1.forward", "agent1.yaw")},
                   "thrust_edges": {a: _opened(d.run_mask, a) for a in d.run_mask.inputs if a in d.view.thrust}}
            print(json.dumps(row), flush=True)
            if args.out is not None:
                args.out.parent.mkdir(parents=True, exist_ok=True)
                with open(args.out, "a") as f:
                    f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    main()
