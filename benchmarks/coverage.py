"""Coverage (the baseline cell's distance from each evaluation state to its nearest training
state): ``icwm_mj.evaluation.metrics.nearest_training_distance`` against scipy's k-d tree, the
method it replaced, on the same points in the same run, one thread.

Data shaped like a paper-profile baseline cell: 80,000 standardized training states in 16 and 20
dimensions (navigation 4 agents, two_door), 3,000 evaluation states near the training data
(in-distribution) and 3,000 far from it (the adversarial set at high σ, where a tree prunes least).
CPU seconds (``time.process_time``), alternating rounds, the median counts; the distances agree
to the printed tolerance. The last line is one JSON object {"rows": [...]}.

    python benchmarks/coverage.py            # 80,000 training states
    python benchmarks/coverage.py --quick    # 20,000
"""

from __future__ import annotations

import argparse
import json
import statistics
import time

import numpy as np
from scipy.spatial import cKDTree
from threadpoolctl import threadpool_limits

from icwm_mj.evaluation.metrics import nearest_training_distance


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="20,000 training states instead of 80,000")
    n_train = 20_000 if ap.parse_args().quick else 80_000
    rng = np.random.default_rng(0)
    rows = []
    with threadpool_limits(1):
        for d in (16, 20):
            train = rng.normal(size=(n_train, d))
            for name, scale in (("near", 1.0), ("far", 3.0)):
                points = rng.normal(size=(3_000, d)) * scale
                times = {"ours": [], "kdtree": []}
                out = {}
                for _ in range(3):
                    for key in ("ours", "kdtree"):
                        t0 = time.process_time()
                        out[key] = (nearest_training_distance(train, points) if key == "ours"
                                    else cKDTree(train).query(points)[0])
                        times[key].append(time.process_time() - t0)
                ours, ref = out["ours"], out["kdtree"]
                err = float(np.abs(ours - ref).max())
                t_ours, t_ref = statistics.median(times["ours"]), statistics.median(times["kdtree"])
                print(f"d={d:2d} {name:4s}: ours {t_ours:.2f} s, k-d tree {t_ref:.2f} s, {t_ref / t_ours:.1f}x; "
                      f"max |difference| {err:.1e}", flush=True)
                rows.append({"name": f"coverage_d{d}_{name}", "ours": round(t_ours, 3), "baseline": round(t_ref, 3),
                             "ratio": round(t_ref / t_ours, 2), "unit": "CPU s", "max_abs_diff": err})
    print(json.dumps({"rows": rows}))


if __name__ == "__main__":
    main()
