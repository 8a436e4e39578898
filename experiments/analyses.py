"""``python -m experiments.analyses``: the out-of-distribution analyses (issue 13) on the cells of a
sweep finished so far; ``python -m experiments.run ... --analysis NAME|all`` runs them after the sweep.

The analyses themselves live in :mod:`icwm_mj.analyses` (one module per analysis, the registry
``ANALYSES`` and :class:`AnalysisOptions`); the paper's numbers they compare with in
:mod:`icwm_mj.evaluation.paper`. This module is their command line and re-exports
``ANALYSES``, ``load_maps`` and ``report_sections`` for the scripts and tests that import them here.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Sequence

from icwm_mj.analyses import ANALYSES, DEFAULT_OPTIONS, AnalysisOptions, report_sections
from icwm_mj.evaluation.error_density import load_maps
from icwm_mj.io import atomic_write_text
from icwm_mj.sweep.report import uniform_tables


def options(ablation_sigmas: Sequence[float] | None = None, matrix_sigmas: Sequence[float] | None = None,
            uncertainty_sigmas: Sequence[float] | None = None) -> AnalysisOptions:
    """The :class:`AnalysisOptions` of the command-line flags: an empty or missing flag keeps the
    default, except ``--matrix-sigmas`` given with no value, which skips the matrix-gate ablation."""
    opts = DEFAULT_OPTIONS
    if ablation_sigmas:
        opts = dataclasses.replace(opts, ablation_sigmas=tuple(ablation_sigmas))
    if matrix_sigmas is not None:
        opts = dataclasses.replace(opts, matrix_sigmas=tuple(matrix_sigmas))
    if uncertainty_sigmas:
        opts = dataclasses.replace(opts, uncertainty_sigmas=tuple(uncertainty_sigmas))
    return opts


def replicate_limits(values: Sequence[str] | None) -> dict[str | None, int]:
    """``["2", "error-density=1"]`` -> ``{None: 2, "error-density": 1}``: how many replicates each analysis
    uses (None: the default for the others); raises naming a bad entry."""
    out: dict[str | None, int] = {}
    for v in values or ():
        name, _, n = v.rpartition("=")
        if name and name not in ANALYSES:
            raise SystemExit(f"--analysis-replicates: unknown analysis {name!r} (known: {sorted(ANALYSES)})")
        if not n.isdigit() or int(n) < 1:
            raise SystemExit(f"--analysis-replicates: {v!r} is not N or NAME=N with N >= 1")
        out[name or None] = int(n)
    return out


def run_analyses(ctx, names: Sequence[str], opts: dict[str, AnalysisOptions], processes: int = 1,
                 log: str = "run") -> int:
    """Run the analyses ``names`` (with ``opts[name]``) on ``ctx``'s sweep; their rows and report
    sections join ``ctx`` in the order of ``names``, and a failing one leaves a "FAILED" section
    without losing the others. Returns how many failed.

    ``processes > 1`` runs that many analyses at once, each in a spawned process: they share nothing
    but the cell store, where a cell two of them need (a probe set) is computed once, under its
    lock (:func:`icwm_mj.sweep.cells.execute_cell`), so the rows are those of a run one after
    another. (navigation's four-agent analyses took 60 min on one core while the other idled:
    uncertainty 38, mask ablation 11, error density 10.)"""
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    jobs = [(ctx.env, ctx.profile, ctx.root, ctx.out_dir, ctx.plan, name, opts[name], log) for name in names]
    if processes > 1 and len(jobs) > 1:
        with ProcessPoolExecutor(min(processes, len(jobs)), mp_context=get_context("spawn")) as pool:
            outcomes = list(pool.map(_analysis, *zip(*jobs)))
    else:
        outcomes = [_analysis(*job) for job in jobs]
    for name, (rows, sections, error) in zip(names, outcomes):
        ctx.rows += rows
        ctx.report_sections += sections
        if error:
            ctx.add_report_section(f"Analysis {name}: FAILED", f"`{error}`")
    return sum(error is not None for *_, error in outcomes)


def _analysis(env, profile, root, out_dir, plan, name: str, opts: AnalysisOptions, log: str):
    """One analysis in a context of its own: (its rows, its report sections, the error or None)."""
    import time
    import traceback

    from icwm_mj.sweep import CellStore, SweepContext

    ctx = SweepContext(env, profile, root, out_dir, plan, CellStore(root))
    t0, error = time.time(), None
    print(f"[{log}] analysis {name} ...", flush=True)
    try:
        ANALYSES[name](ctx, opts)
        print(f"[{log}] analysis {name}: {time.time() - t0:.0f} s", flush=True)
    except Exception as err:  # noqa: BLE001 - one failing analysis does not lose the others
        traceback.print_exc()
        error = f"{type(err).__name__}: {err}"
    return ctx.rows, ctx.report_sections, error


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m experiments.analyses --env ENV --profile P [--analysis NAME ...]``: run the
    analyses on the sweep cells finished so far, without running the sweep (safe beside a running
    ``experiments.run`` on the same store: analysis cells live in their own folders). Writes the
    analyses' files and ``analyses.md`` (every section) into ``OUT/ENV/PROFILE``."""
    import argparse
    import sys

    from icwm_mj.sweep import CellStore, SweepContext, build_plan, load_profile

    ap = argparse.ArgumentParser(prog="python -m experiments.analyses", description=main.__doc__.splitlines()[0])
    ap.add_argument("--env", required=True)
    ap.add_argument("--profile", default="smoke")
    ap.add_argument("--profile-file", default=None)
    ap.add_argument("--out", default="runs")
    ap.add_argument("--agents", type=int, nargs="+", default=None,
                    help="a slice, as experiments.run cut it: its files go to OUT/ENV/PROFILE/slices/NAME")
    ap.add_argument("--obs", nargs="+", default=None, help="a slice's observation modes (as experiments.run)")
    ap.add_argument("--regime", nargs="+", default=None, help="a slice's collection regimes (as experiments.run)")
    ap.add_argument("--replicate", type=int, nargs="+", default=None,
                    help="a slice's replicates (as experiments.run); --replicates N then counts within them")
    ap.add_argument("--analysis", nargs="+", default=["all"], help="names, or all")
    ap.add_argument("--ablation-sigmas", nargs="+", type=float, default=None,
                    help="retrain the mask ablation at these σ only (default: all)")
    ap.add_argument("--replicates", nargs="+", default=None,
                    help="use the models of the first N replicates of each cell only (default: all); NAME=N for "
                         "one analysis, e.g. 2 error-density=1")
    ap.add_argument("--uncertainty-sigmas", nargs="+", type=float, default=None,
                    help=f"σ of the spine-and-cloud fits (default {DEFAULT_OPTIONS.uncertainty_sigmas})")
    ap.add_argument("--workers", type=int, default=1, help="analyses run at once, each in its own process")
    ap.add_argument("--render-only", action="store_true",
                    help="only re-render NAME.md and analyses.md from the NAME.json files already there")
    ap.add_argument("--matrix-sigmas", nargs="*", type=float, default=None,
                    help=f"σ of the matrix-gate ablation (default {DEFAULT_OPTIONS.matrix_sigmas}; none: skip it)")
    args = ap.parse_args(argv)
    limits = replicate_limits(args.replicates)
    opts = options(ablation_sigmas=args.ablation_sigmas, matrix_sigmas=args.matrix_sigmas,
                   uncertainty_sigmas=args.uncertainty_sigmas)
    from icwm_mj.sweep.plan import read_expert_pins
    from icwm_mj.sweep.profile import ProfileError
    from icwm_mj.sweep.slices import slice_dir, slice_overrides

    try:
        profile = load_profile(args.env, args.profile, path=args.profile_file,
                               overrides=slice_overrides(args.agents, args.obs, args.regime, args.replicate))
    except ProfileError as err:                       # a bad env or preset: one line, exit 2, nothing written
        print(f"experiments.analyses: {err}", file=sys.stderr)
        return 2
    root = Path(args.out)
    out_dir = slice_dir(root, args.env, args.profile, args.agents, args.obs, args.regime, args.replicate)
    out_dir.mkdir(parents=True, exist_ok=True)
    experts = read_expert_pins(root / args.env / args.profile / "experts.json")   # experiments.run's pins
    ctx = SweepContext(args.env, profile, root, out_dir, build_plan(profile, experts=experts), CellStore(root))
    names = [] if args.render_only else list(ANALYSES) if args.analysis == ["all"] else args.analysis
    failed = run_analyses(ctx, names, {n: dataclasses.replace(opts, replicates=limits.get(n, limits.get(None)))
                                       for n in names}, processes=args.workers, log="analyses")
    atomic_write_text(out_dir / "analyses.md", uniform_tables(f"# {args.env}: out-of-distribution analyses (profile "
                                                              f"`{args.profile}`, cells finished so far)\n\n"
                                                              + report_sections(ctx)))
    print(f"[analyses] wrote {out_dir / 'analyses.md'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())

__all__ = ["ANALYSES", "AnalysisOptions", "load_maps", "main", "options", "replicate_limits", "report_sections"]
