"""PCMCI+ speed and memory: ours (icwm_mj.discovery) against tigramite 5.2 on the same data.

Every run is its own subprocess (fresh interpreter, BLAS at one thread, peak RSS from
``resource``); ours and tigramite alternate per case, and the graphs, p- and val-matrices are
compared. Our runs under a second are repeated three times and the median is reported.

    python benchmarks/discovery.py            # full: (12,30k) (14,84k) (40,5k) x 2 CI tests,
                                              # ours alone at (40,300k), navigation-sized
    python benchmarks/discovery.py --quick    # reduced, under a minute

Data: VAR(1) with self-links U(0.3, 0.6) and 1.5 N random cross links, spectral radius <= 0.9,
Gaussian noise, seed 0 (as in the reference notes). "nav": a 2-agent navigation-sized problem
(per agent pos, vel, goal, 12 lidar; 2 force actions each = 40 variables; episodes of 100
steps; the peer-goal columns are missing (-99) in a third of the episodes each).
"missing at random": the same VAR data in episodes with a share of the values (1%, 5%, 20%)
set missing (-99) independently at random, as sensor drop-outs: every test then has its own
sample set (tigramite's per-test removal). The issue's sizes: robust_parcorr with the paper's
settings (tau_min 1, max_conds_py 3, max_conds_px 0) on 8 variables x 3 episodes x 4,000
steps, and ParCorr on 6 variables x 4,000 steps; and the benchmark's (12, 30000) with both tests.
Rows of (40, 300000) compare against the reference's per-test estimate for tigramite
(4.4 h ParCorr, 17 h RobustParCorr), which was not run.

"navigation paper": a real 2-agent navigation dataset (sigma = 0.99, the default expert) with
the paper's settings (robust_parcorr, tau_min = tau_max = 1, pc_alpha 0.1, max_conds_py 3,
max_conds_px 0, terminal frames kept with missing actions): ours at the paper's 315,700
transitions on the 12-column discovery view and on all non-constant columns (the bar: <= 5 s
per dataset, judged on CPU time, which the rows also report; once more on the view with
navigation's default settings, ParCorr with ``own_past``, which tigramite lacks), and ours vs
tigramite side by side
on its first 20 episodes (10,000 transitions). Peak RSS of these rows includes loading the dataset.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
REFERENCE_ESTIMATE_S = {"parcorr": 15700.0, "robust_parcorr": 60800.0}  # pcmci.md section 6


def var_data(n_vars: int, n_steps: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    a = np.diag(rng.uniform(0.3, 0.6, n_vars))
    for _ in range(int(1.5 * n_vars)):
        i, j = rng.choice(n_vars, 2, replace=False)
        a[j, i] = rng.choice([-1, 1]) * rng.uniform(0.2, 0.5)
    radius = np.abs(np.linalg.eigvals(a)).max()
    if radius > 0.9:
        a *= 0.9 / radius
    x = np.zeros((n_steps + 200, n_vars))
    noise = rng.normal(size=x.shape)
    for t in range(1, n_steps + 200):
        x[t] = a @ x[t - 1] + noise[t]
    return x[200:]


def nav_data(n_episodes: int, seed: int = 0, steps: int = 100) -> list[np.ndarray]:
    """Two point-mass agents driving to goals; columns per agent: x, y, vx, vy, gx, gy,
    lidar00..11, then ux, uy for both agents. Peer goals are missing (-99) in a third of the
    episodes each. Each lidar channel is a low-pass reading of the peer's range along its
    ray (one step of latency), so the sensors do not form a contemporaneous clique.
    Goals and positions carry noise: an exactly constant goal, or pos(t) = pos(t-1) + 0.1
    vel(t) exactly, makes a node a deterministic function of its conditions, where
    tigramite's statistic is round-off noise (ours returns val 0, p 1 there)."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    rays = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    episodes = []
    for e in range(n_episodes):
        pos = rng.uniform(-1, 1, (2, 2))
        vel = np.zeros((2, 2))
        goal = rng.uniform(-1, 1, (2, 2))
        lidar = np.zeros((2, 12))
        sigma = rng.uniform(0.1, 1.0)              # soft-intervention strength
        rows = []
        for _ in range(steps):
            u = np.clip((goal - pos) - 0.5 * vel + sigma * rng.normal(size=(2, 2)), -1, 1)
            rows.append(np.concatenate(
                [np.concatenate([pos[k], vel[k], goal[k] + 0.02 * rng.normal(size=2), lidar[k]])
                 for k in range(2)] + [u.ravel()]))
            rel = pos[::-1] - pos
            lidar = 0.6 * lidar + 0.4 * np.clip(rel @ rays.T, 0, None) \
                + 0.05 * rng.normal(size=(2, 12))
            vel = 0.75 * vel + 0.1 * u + 0.01 * rng.normal(size=(2, 2))
            pos = pos + 0.1 * vel + 0.002 * rng.normal(size=(2, 2))
        ep = np.array(rows)
        if e % 3 == 1:
            ep[:, 4:6] = -99.0              # agent 0's goal hidden from the logged state
        elif e % 3 == 2:
            ep[:, 22:24] = -99.0            # agent 1's goal hidden
        episodes.append(ep)
    return episodes


NAV_PAPER = ROOT / "data" / "discovery" / "navigation" / "paper" / "full" / "seed0" / "train-sigma0.99.arrow"


def nav_paper_episodes(view: bool, episodes: int | None = None) -> list[np.ndarray]:
    """Episodes of the navigation paper-size dataset (collected once, then reused), as
    [view or every non-constant column] arrays with terminal frames (actions missing)."""
    sys.path.insert(0, str(ROOT))
    from icwm_mj.collect.datasets import PROFILES, CollectSpec, collect_to
    from icwm_mj.discovery.view import discovery_view
    from icwm_mj.experts import load_expert

    n = PROFILES["paper"].train_transitions("navigation", 2, "full")
    spec = CollectSpec("navigation", "train", "full", None, 0.99, transitions=n, seed=0, batch=64)
    ds = collect_to(NAV_PAPER, spec, load_expert("navigation", n_agents=2), progress=False)
    eps, names = ds.pcmci_episodes(terminal=True)
    eps = eps[:episodes] if episodes else eps
    if view:
        v = discovery_view(ds.schema, ds.action_schema)
        cols = [names.index(c) for c in v.names]
    else:
        flat = np.concatenate(eps)
        cols = [k for k in range(flat.shape[1]) if np.unique(flat[flat[:, k] != -99.0, k]).size > 1]
    return [e[:, cols] for e in eps]


def missing_at_random(data: list[np.ndarray], share: float, seed: int = 1) -> list[np.ndarray]:
    """Copies of the episodes with each value set missing (-99) with probability ``share``."""
    rng = np.random.default_rng(seed)
    out = [ep.copy() for ep in data]
    for ep in out:
        ep[rng.uniform(size=ep.shape) < share] = -99.0
    return out


def case_data(case: dict):
    if case["kind"] == "var":
        return var_data(case["N"], case["T"])
    if case["kind"] == "varmiss":
        eps = [var_data(case["N"], case["T"], seed=s) for s in range(case["episodes"])]
        return missing_at_random(eps, case["missing"])
    if case["kind"] == "navpaper":
        return nav_paper_episodes(case["view"], case.get("episodes"))
    return nav_data(case["episodes"])


def child(args) -> None:
    """Run one discovery in this process and report wall time and peak memory as JSON."""
    case = json.loads(args.case)
    data = case_data(case)
    flag = -99.0 if case["kind"] in ("nav", "navpaper", "varmiss") else None
    paper = dict(tau_min=1, max_conds_py=3, max_conds_px=0) \
        if case["kind"] == "navpaper" or case.get("paper") else {}
    if args.child == "ours":
        sys.path.insert(0, str(ROOT))
        from icwm_mj.discovery import pcmciplus
        run = lambda: pcmciplus(data, tau_max=1, pc_alpha=0.1, ci_test=case["test"],  # noqa: E731
                                missing_flag=flag, own_past=bool(case.get("own_past")), progress=False,
                                **paper)
    else:
        from tigramite import data_processing as pp
        from tigramite.independence_tests.parcorr import ParCorr
        from tigramite.independence_tests.robust_parcorr import RobustParCorr
        from tigramite.pcmci import PCMCI
        if isinstance(data, list):
            frame = pp.DataFrame({m: ep for m, ep in enumerate(data)},
                                 analysis_mode="multiple", missing_flag=flag)
        else:
            frame = pp.DataFrame(data, missing_flag=flag)
        test = {"parcorr": ParCorr, "robust_parcorr": RobustParCorr}[case["test"]]()
        pcmci = PCMCI(frame, test)
        run = lambda: pcmci.run_pcmciplus(tau_max=1, pc_alpha=0.1, **paper)  # noqa: E731
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    t0, c0 = time.perf_counter(), time.process_time()
    res = run()
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    np.savez(args.out, graph=res["graph"], p=res["p_matrix"], val=res["val_matrix"])
    print(json.dumps({"wall": wall, "cpu": cpu, "peak_mb": peak, "base_mb": base}))


def spawn(which: str, case: dict, out: str, timeout: float | None) -> dict | None:
    cmd = [sys.executable, __file__, "--child", which, "--case", json.dumps(case), "--out", out]
    env = dict(os.environ, OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, env=env,
                              check=True)
    except subprocess.TimeoutExpired:
        return None
    except subprocess.CalledProcessError as err:
        raise RuntimeError(f"{which} {case} failed:\n{err.stderr[-3000:]}") from err
    return json.loads(proc.stdout.strip().splitlines()[-1])


def ours(case: dict, out: str) -> dict:
    """Our run; one under a second is repeated twice more and the median taken (at tens of
    milliseconds one run's wall time is mostly scheduler noise)."""
    runs = [spawn("ours", case, out, None)]
    if runs[0]["wall"] < 1.0:
        runs += [spawn("ours", case, out, None) for _ in range(2)]
    runs.sort(key=lambda r: r["wall"])
    return runs[len(runs) // 2]


def label(case: dict) -> str:
    if case["kind"] == "varmiss":
        eps = f"{case['episodes']}x" if case["episodes"] > 1 else ""
        settings = " paper" if case.get("paper") else ""
        return (f"{case['test']} (N={case['N']}, T={eps}{case['T']}){settings}, "
                f"{case['missing']:.0%} missing at random")
    if case["kind"] == "var":
        return f"{case['test']} (N={case['N']}, T={case['T']})"
    if case["kind"] == "navpaper":
        cols = "12 view cols" if case["view"] else "all non-const cols"
        size = f"{case['episodes']} episodes" if case.get("episodes") else "315,700 transitions"
        own = " + own_past (navigation's default)" if case.get("own_past") else ""
        return f"{case['test']} navigation paper settings{own}, {cols}, {size}"
    return f"{case['test']} nav-2agent ({case['episodes']} episodes x 100, missing)"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="reduced run, under a minute")
    parser.add_argument("--child", choices=["ours", "tigramite"], help=argparse.SUPPRESS)
    parser.add_argument("--case", help=argparse.SUPPRESS)
    parser.add_argument("--out", help=argparse.SUPPRESS)
    parser.add_argument("--baseline-timeout", type=float, default=None,
                        help="seconds after which a tigramite run is abandoned")
    parser.add_argument("--prepare", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--only-navigation-paper", action="store_true",
                        help="run only the navigation paper-size cases")
    parser.add_argument("--only-missing", action="store_true",
                        help="run only the missing-at-random cases")
    args = parser.parse_args()
    if args.prepare:
        nav_paper_episodes(True)
        return
    if args.child:
        child(args)
        return

    tests = ["parcorr", "robust_parcorr"]
    shares = (0.01, 0.05, 0.2)
    if args.quick:
        side = [dict(kind="var", N=8, T=3000, test=t) for t in tests]
        side.append(dict(kind="nav", episodes=2, test="robust_parcorr"))
        side.append(dict(kind="navpaper", view=True, episodes=4, test="robust_parcorr"))
        side += [dict(kind="varmiss", N=8, T=1000, episodes=3, test="robust_parcorr", paper=True,
                      missing=m) for m in shares]
        side += [dict(kind="varmiss", N=6, T=2000, episodes=1, test="parcorr", missing=m)
                 for m in shares]
        alone = [dict(kind="var", N=40, T=30000, test="parcorr")]
        alone.append(dict(kind="nav", episodes=30, test="robust_parcorr"))
    else:
        side = [dict(kind="var", N=n, T=t, test=ci) for n, t in ((12, 30000), (14, 84000),
                                                                 (40, 5000)) for ci in tests]
        side.append(dict(kind="nav", episodes=20, test="robust_parcorr"))
        side += [dict(kind="navpaper", view=v, episodes=20, test="robust_parcorr") for v in (True, False)]
        side += [dict(kind="varmiss", N=8, T=4000, episodes=3, test="robust_parcorr", paper=True,
                      missing=m) for m in shares]
        side += [dict(kind="varmiss", N=6, T=4000, episodes=1, test="parcorr", missing=m)
                 for m in shares]
        side += [dict(kind="varmiss", N=12, T=30000, episodes=1, test=ci, missing=m)
                 for ci in tests for m in shares]
        alone = [dict(kind="var", N=40, T=300000, test=t) for t in tests]
        alone.append(dict(kind="nav", episodes=300, test="robust_parcorr"))
        alone += [dict(kind="navpaper", view=v, test="robust_parcorr") for v in (True, False)]
        # navigation's default settings: parcorr (on 1%-noise data: noise costs nothing here) and
        # own_past (PC1 conditions on Y's own past; not in tigramite)
        alone.append(dict(kind="navpaper", view=True, test="parcorr", own_past=True))

    if args.only_navigation_paper:
        side = [c for c in side if c["kind"] == "navpaper"]
        alone = [c for c in alone if c["kind"] == "navpaper"]
    if args.only_missing:
        side = [c for c in side if c["kind"] == "varmiss"]
        alone = []
    rows, checks, ours_only = [], [], []
    header = f"{'case':58s} {'ours s':>9s} {'tigr. s':>9s} {'speed-up':>9s} " \
             f"{'ours MB':>8s} {'tigr. MB':>8s} {'same graph':>10s} {'max|dp|':>8s}"
    print(header, flush=True)
    print("-" * len(header))
    if any(c["kind"] == "navpaper" for c in side + alone):
        # collect the dataset once, before any timing, in its own process (a child inherits its
        # parent's peak RSS across fork + exec, which would inflate every measurement)
        subprocess.run([sys.executable, __file__, "--prepare"], check=True)
    with tempfile.TemporaryDirectory() as tmp:
        for case in side:
            a = ours(case, f"{tmp}/ours.npz")
            b = spawn("tigramite", case, f"{tmp}/tig.npz", args.baseline_timeout)
            name = label(case)
            if b is None:
                print(f"{name:58s} {a['wall']:9.2f} {'timeout':>9s}", flush=True)
                continue
            ro, rt = np.load(f"{tmp}/ours.npz"), np.load(f"{tmp}/tig.npz")
            same = bool(np.array_equal(ro["graph"], rt["graph"]))
            dp = float(np.abs(ro["p"] - rt["p"]).max())
            dv = float(np.abs(ro["val"] - rt["val"]).max())
            checks.append({"name": name, "identical_graph": same, "max_abs_dp": dp,
                           "max_abs_dval": dv})
            print(f"{name:58s} {a['wall']:9.2f} {b['wall']:9.2f} {b['wall'] / a['wall']:8.0f}x "
                  f"{a['peak_mb']:8.0f} {b['peak_mb']:8.0f} {str(same):>10s} {dp:8.1e}", flush=True)
            if case["kind"] == "varmiss" and not (same and dp <= 1e-8 and dv <= 1e-8):
                raise SystemExit(f"{name}: ours differs from tigramite (same graph {same}, "
                                 f"max|dp| {dp:.1e}, max|dval| {dv:.1e})")
            rows.append({"name": f"pcmciplus {name} wall", "ours": a["wall"],
                         "baseline": b["wall"], "ratio": b["wall"] / a["wall"], "unit": "s"})
            rows.append({"name": f"pcmciplus {name} peak RSS", "ours": a["peak_mb"],
                         "baseline": b["peak_mb"], "ratio": b["peak_mb"] / a["peak_mb"],
                         "unit": "MB"})
        for case in alone:
            a = ours(case, f"{tmp}/ours.npz")
            name = label(case)
            est = REFERENCE_ESTIMATE_S.get(case["test"]) if case.get("N") == 40 and \
                case.get("T") == 300000 else None
            extra = f"{est:9.0f} {est / a['wall']:8.0f}x (tigramite estimate)" if est else \
                f"{'-':>9s} {'-':>9s}"
            print(f"{name:58s} {a['wall']:9.2f} {extra}  ours {a['peak_mb']:.0f} MB, CPU {a['cpu']:.2f} s",
                  flush=True)
            if est:
                rows.append({"name": f"pcmciplus {name} wall vs tigramite estimate",
                             "ours": a["wall"], "baseline": est, "ratio": est / a["wall"],
                             "unit": "s"})
            else:
                # the 5 s bar is judged on CPU time: on a shared machine wall time is mostly waiting
                ours_only.append({"name": f"pcmciplus {name} wall", "ours": a["wall"], "cpu_s": a["cpu"],
                                  "peak_mb": a["peak_mb"], "unit": "s",
                                  **({"meets_5s_bar": a["cpu"] <= 5.0} if case["kind"] == "navpaper" else {})})
    print("peak RSS includes the interpreter and imports (tigramite's ~105 MB).")
    print(json.dumps({"rows": rows, "checks": checks, "ours_only": ours_only}))


if __name__ == "__main__":
    main()
