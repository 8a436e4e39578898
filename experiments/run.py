"""``python -m experiments.run``: the whole ICWM pipeline for one env as a resumable sweep.

expert -> σ-mixture datasets and the three evaluation sets -> ground truth -> PC and PCMCI+ masks
(scored against the ground truth in their own ``score`` cells, which nothing downstream needs)
-> the six world models x K seeds (one K-member ensemble per cell) -> evaluation (with the
persistence and linear baselines of the same cell) -> ``results.parquet`` / ``results.csv`` ->
figures -> ``report.md``, all in ``OUT/ENV/PROFILE/``. The grid is data:
``experiments/profiles/ENV.toml`` (presets ``smoke``, ``paper``, ``paper-high``).

Cells are content-addressed folders under ``OUT/cells/`` shared by every env and preset, so a new
model reuses the datasets and masks, and re-running the same command resumes a killed sweep.

    python -m experiments.run --env give_way --profile smoke            # minutes
    python -m experiments.run --env give_way --profile paper --dry-run  # plan + time estimate
    python -m experiments.run --env navigation --profile paper --agents 2 --obs full --workers 2
    python -m experiments.run --env two_door --profile paper --executor ray --address HOST:6379 --out /shared/runs
    python -m experiments.run --env give_way --profile paper --analysis all   # + experiments.analyses
    python -m experiments.run --env navigation --profile paper --agents 2 --obs full --budget-minutes 140

With ``--budget-minutes`` a run starts only the cells estimated to end within the budget, writes
the table and report of the cells done so far (the analyses wait for a run that finishes the grid)
and exits with status 3 when cells are left; the same command resumes them.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m experiments.run", description=__doc__.splitlines()[0])
    ap.add_argument("--env", required=True, choices=("navigation", "give_way", "two_door"))
    ap.add_argument("--profile", default="smoke",
                    help="preset in experiments/profiles/ENV.toml (smoke|paper|paper-high)")
    ap.add_argument("--profile-file", default=None,
                    help="another profile TOML instead of experiments/profiles/ENV.toml")
    ap.add_argument("--agents", type=int, nargs="+", default=None, help="restrict agent counts (navigation: 2 3 4)")
    ap.add_argument("--obs", nargs="+", default=None, help="restrict observation modes")
    ap.add_argument("--regime", nargs="+", default=None, help="restrict collection regimes (e.g. normal)")
    ap.add_argument("--replicate", type=int, nargs="+", default=None,
                    help="restrict replicates (training-data seeds 0..replicates-1), e.g. 0 1: a block in "
                         "slices that each fit a sitting")
    ap.add_argument("--executor", default="local", choices=("local", "ray", "serial"))
    ap.add_argument("--address", default=None, help="Ray cluster address (default: start a local instance)")
    ap.add_argument("--workers", type=int, default=min(2, os.cpu_count() or 1), help="parallel cells")
    ap.add_argument("--out", default="runs", help="cell store and outputs (storage every worker sees)")
    ap.add_argument("--budget-minutes", type=float, default=None,
                    help="wall minutes this run may take: start only the cells estimated to end within it, "
                         "then write the outputs so far and exit 3 if cells are left (rerun to resume)")
    ap.add_argument("--dry-run", action="store_true", help="print the plan and a time estimate, run nothing")
    ap.add_argument("--where", nargs="+", default=None, metavar="TERM",
                    help="print the folder of each cell matching every TERM (COLUMN=VALUE of OUT/ENV/PROFILE/"
                         "index.csv, e.g. stage=dataset kind=train sigma=0.5 replicate=0, or a label "
                         "substring); run nothing")
    ap.add_argument("--ls", action="store_true",
                    help="print the run index (the cells matching --where, if given) as a table; run nothing")
    ap.add_argument("--report-only", action="store_true",
                    help="write the table, figures and report from the cells done so far; run nothing "
                         "(safe while another invocation is still running)")
    ap.add_argument("--analysis", default=None, help="NAME or 'all': run icwm_mj.analyses.ANALYSES after the sweep")
    ap.add_argument("--analysis-replicates", nargs="+", default=None,
                    help="the analyses use the models of the first N replicates of each cell (default: all); "
                         "NAME=N for one analysis, e.g. 2 error-density=1")
    ap.add_argument("--ablation-sigmas", nargs="+", type=float, default=None,
                    help="retrain the mask ablation at these σ only (default: all)")
    ap.add_argument("--rates-from", nargs="*", default=[],
                    help="cell stores (OUT) or sweep outputs with a rates.json (e.g. results/give_way) whose "
                         "measured per-cell costs feed the estimate")
    ap.add_argument("--refresh-experts", action="store_true",
                    help="re-resolve each setting's default expert instead of the ones pinned in OUT/ENV/PROFILE/"
                         "experts.json at the first run (a new expert means new datasets and everything after)")
    ap.add_argument("--device", default=None, choices=("cpu", "cuda"),
                    help="where the model cells train (default: the profile's, cpu); a cell's key does not "
                         "depend on it, its done.json records it (the analyses' refits stay on the CPU)")
    ap.add_argument("--no-progress", action="store_true")
    return ap


def _unwritable(out: Path) -> str | None:
    """Why ``out`` cannot hold a sweep (a file, or a folder this user cannot write), or None."""
    p = out
    while not p.exists() and p != p.parent:
        p = p.parent
    if not p.is_dir():
        return f"{p} is not a directory"
    if not os.access(p, os.W_OK | os.X_OK):
        return f"{p} is not writable"
    return None


def _runs_log(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _append(path: Path, rec: dict) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "a") as fh:
        fh.write(json.dumps(rec) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def invocations(log: list[dict], store, plan) -> list[dict]:
    """One record per invocation: wall seconds and commit (None where the log predates recording
    it); a start without an end was killed, and its wall time runs to its last heartbeat (written
    every 30 s), or to the last cell it finished."""
    starts = {r["id"]: r for r in log if r["event"] == "start" and not r.get("dry_run")}
    ends = {r["id"]: r for r in log if r["event"] == "end"}
    beats: dict[str, float] = {}
    for r in log:
        if r["event"] in ("heartbeat", "killed"):
            beats[r["id"]] = max(beats.get(r["id"], 0.0), r["time"])
    finished = []
    for c in plan.cells:
        p = store.path(c) / "done.json"
        if p.exists():
            finished.append(p.stat().st_mtime)
    out = []
    order = sorted(starts.values(), key=lambda r: r["time"])
    for i, s in enumerate(order):
        run = {"id": s["id"], "commit": s.get("commit")}
        if s["id"] in ends:
            out.append({**run, "wall_seconds": ends[s["id"]]["time"] - s["time"], "killed": False})
        else:
            nxt = order[i + 1]["time"] if i + 1 < len(order) else float("inf")
            last = max([t for t in finished if s["time"] <= t < nxt] + [beats.get(s["id"], s["time"])])
            explicit = any(r["event"] == "killed" and r["id"] == s["id"] for r in log)
            out.append({**run, "wall_seconds": last - s["time"], "killed": explicit or i + 1 < len(order),
                        "open": not explicit and i + 1 == len(order)})
    return out


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    from icwm_mj.sweep import CellStore, build_plan, describe, load_profile, measured_rates

    if args.executor == "ray" and not args.dry_run:
        import importlib.util

        if importlib.util.find_spec("ray") is None:   # one line, exit 2, nothing written
            print("experiments.run: --executor ray needs Ray: pip install -e '.[ray]'", file=sys.stderr)
            return 2
    if args.device == "cuda" and not (args.dry_run or args.where or args.ls or args.report_only):
        import torch

        if not torch.cuda.is_available():            # refused before any cell runs
            print("experiments.run: --device cuda: no CUDA device is available here", file=sys.stderr)
            return 2
    if args.device:                                   # read by the model stage, in every worker it spawns
        from icwm_mj.sweep.stages import DEVICE_ENV

        os.environ[DEVICE_ENV] = args.device
    if args.workers < 1:
        print(f"experiments.run: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.budget_minutes is not None and not args.budget_minutes > 0:
        print(f"experiments.run: --budget-minutes must be > 0, got {args.budget_minutes}", file=sys.stderr)
        return 2
    problem = _unwritable(Path(args.out)) if not (args.dry_run or args.where or args.ls) else None
    if problem:                                       # before experts.json or runs.jsonl is written
        print(f"experiments.run: --out {args.out}: {problem}", file=sys.stderr)
        return 2
    if args.analysis or args.analysis_replicates:     # refused before any cell runs, not after the sweep
        from experiments.analyses import ANALYSES, replicate_limits

        if args.analysis and args.analysis != "all" and args.analysis not in ANALYSES:
            raise SystemExit(f"--analysis: unknown analysis {args.analysis!r} (known: all, {', '.join(ANALYSES)})")
        replicate_limits(args.analysis_replicates)

    from icwm_mj.sweep.plan import read_expert_pins
    from icwm_mj.sweep.profile import ProfileError
    from icwm_mj.sweep.slices import slice_dir, slice_overrides

    try:
        profile = load_profile(args.env, args.profile, path=args.profile_file,
                               overrides=slice_overrides(args.agents, args.obs, args.regime, args.replicate))
    except ProfileError as err:                       # a bad env, preset or key: one line, exit 2
        print(f"experiments.run: {err}", file=sys.stderr)
        return 2
    root = Path(args.out).resolve()
    out_dir = slice_dir(root, args.env, args.profile, args.agents, args.obs, args.regime, args.replicate)
    store = CellStore(root)
    t_plan = time.time()
    pins_path = root / args.env / args.profile / "experts.json"      # pinned per profile, not per slice
    experts = {} if args.refresh_experts else read_expert_pins(pins_path)
    plan = build_plan(profile, experts=experts)
    if args.where or args.ls:
        return _lookup(args, plan, store)
    if not args.dry_run:
        from icwm_mj.io import atomic_write_text

        atomic_write_text(pins_path, json.dumps({f"{e}|{n}|{o}": v for (e, n, o), v in sorted(experts.items())},
                                                indent=1))
    try:
        rates = measured_rates([root, *map(Path, args.rates_from)] if (root / "cells").is_dir()
                               else list(map(Path, args.rates_from)))
    except ValueError as err:
        print(f"experiments.run: {err}", file=sys.stderr)
        return 2
    text, info = describe(plan, store, rates, args.workers)
    command = "python -m experiments.run " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    print(f"[run] {args.env}/{args.profile}: {len(plan.cells)} cells ({plan.counts()}), planned in "
          f"{time.time() - t_plan:.1f} s; store {root / 'cells'}")
    print(text)
    if args.dry_run:
        return 0
    if args.report_only:
        from icwm_mj.sweep.executors import RunSummary

        return _outputs(args, profile, root, out_dir, store, plan, RunSummary(), command, None)
    from icwm_mj.sweep.index import write_index

    write_index(plan, store, out_dir)         # before any cell runs: the paths are known now
    from icwm_mj.sweep.cells import StoreLocked

    try:
        with store.lock():
            return _sweep(args, profile, root, out_dir, store, plan, rates, command)
    except StoreLocked as err:
        print(f"experiments.run: --out: {err}", file=sys.stderr)
        return 2


def _sweep(args, profile, root, out_dir, store, plan, rates, command) -> int:
    """Run the plan's pending cells (the store's lock held), then write the outputs."""
    from icwm_mj.sweep import run_plan

    log_path = out_dir / "runs.jsonl"
    run_id = f"{int(time.time() * 1000)}-{os.getpid()}"
    from icwm_mj.sweep.report import _git_commit

    _append(log_path, {"event": "start", "id": run_id, "time": time.time(), "command": command, "commit": _git_commit(),
                       "executor": args.executor, "workers": args.workers})
    import threading

    stop = threading.Event()

    def heartbeat() -> None:      # so the wall time of a run killed with kill -9 is known
        while not stop.wait(30.0):
            _append(log_path, {"event": "heartbeat", "id": run_id, "time": time.time()})

    threading.Thread(target=heartbeat, daemon=True).start()
    try:
        summary = run_plan(plan, root, executor=args.executor, workers=args.workers, address=args.address,
                           progress=not args.no_progress, rates=rates,
                           budget=None if args.budget_minutes is None else args.budget_minutes * 60)
    finally:
        stop.set()
    print(f"[run] {summary.text()}")
    status = _outputs(args, profile, root, out_dir, store, plan, summary, command, (log_path, run_id))
    return 1 if summary.failed else 3 if summary.deferred else status


def _lookup(args, plan, store) -> int:
    """--where / --ls: cells by their coordinates, from the plan and the store (nothing written)."""
    from icwm_mj.sweep import index

    rows = index.rows(plan, store)
    try:
        hits = index.select(rows, args.where) if args.where else rows
    except index.WhereError as err:
        print(f"experiments.run: {err}", file=sys.stderr)
        return 2
    print(index.table(hits) if args.ls else "\n".join(r["path"] for r in hits))
    return 0


def _outputs(args, profile, root, out_dir, store, plan, summary, command, run) -> int:
    """Results table, analyses, figures and report from the finished cells."""
    from icwm_mj.sweep import load_profile
    from icwm_mj.sweep.results import build_rows, write_results

    log_path = out_dir / "runs.jsonl"
    from icwm_mj.sweep.index import write_index
    from icwm_mj.sweep.plan import write_rates

    write_index(plan, store, out_dir)
    write_rates(plan, store, out_dir)
    rows = build_rows(plan, store)
    ctx = None
    if args.analysis and summary.deferred:
        print(f"[run] analyses wait for the {len(summary.deferred)} cells left (rerun the same command)")
    elif args.analysis:
        import dataclasses

        from experiments.analyses import ANALYSES, options, replicate_limits, run_analyses
        from icwm_mj.sweep.context import SweepContext

        limits = replicate_limits(args.analysis_replicates)
        opts = options(ablation_sigmas=args.ablation_sigmas)
        ctx = SweepContext(args.env, profile, root, out_dir, plan, store)
        names = list(ANALYSES) if args.analysis == "all" else [args.analysis]   # checked in main, before the sweep
        # the local pool's workers run whole analyses side by side; serial and Ray runs keep them here
        per = {n: dataclasses.replace(opts, replicates=limits.get(n, limits.get(None))) for n in names}
        run_analyses(ctx, names, per, processes=args.workers if args.executor == "local" else 1)
        rows += ctx.rows
    pq_path, csv_path = write_results(rows, out_dir)
    from icwm_mj.viz.sweep import all_figures

    figures = all_figures(pq_path, out_dir / "figures")
    if run is not None:
        _append(log_path, {"event": "end", "id": run[1], "time": time.time(), "ran": len(summary.ran),
                           "failed": len(summary.failed), "skipped": len(summary.skipped),
                           "deferred": len(summary.deferred)})
    from icwm_mj.sweep.report import write_report

    if out_dir.parent.name == "slices":               # what `python -m experiments.assemble` reads
        from icwm_mj.sweep.slices import write_slice_record

        write_slice_record(out_dir, plan=plan, store=store, runs=invocations(_runs_log(log_path), store, plan),
                           command=command, whole=load_profile(args.env, args.profile, path=args.profile_file))
    report = write_report(out_dir / "report.md", plan=plan, store=store, results_path=pq_path, figures=figures,
                          runs=invocations(_runs_log(log_path), store, plan), command=command,
                          extra_sections=ctx.report_sections if ctx else ())
    print(f"[run] results: {pq_path} ({len(rows)} rows), {csv_path}")
    print(f"[run] report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
