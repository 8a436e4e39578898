"""An env's report from its committed slices: ``python -m experiments.assemble --env navigation
--slices results/navigation/slices/* --out results/navigation``.

Reads only the slice folders (no cell store): concatenates their ``results.parquet``, draws the
figures, tests the claims on the pooled rows and writes a report that says which slices it holds,
which of the grid's (agents, obs, regime) blocks are still missing, and whether the slices ran at
different code versions (icwm_mj.sweep.slices)."""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path


def assemble(folders: list[Path], out: Path, env: str, command: str, profile_file: Path | None = None) -> Path:
    """Write ``out/results.parquet|csv``, ``out/figures/`` and ``out/report.md``; returns the report.

    ``profile_file``: the profile TOML the slices were cut from, when not ``experiments/profiles/ENV.toml``
    (the missing blocks' cost estimate rebuilds their plan from it)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from icwm_mj.io import atomic_write_text
    from icwm_mj.sweep.report import baseline_section, claim_c3, claim_c4, claim_c5, coverage_section, uniform_tables
    from icwm_mj.sweep.results import Results, write_results
    from icwm_mj.sweep.slices import coverage, describe_block, held_replicates, read_slices
    from icwm_mj.viz.sweep import all_figures

    slices = read_slices(folders, env)
    first = slices[0][1]
    table = pa.concat_tables([pq.read_table(d / "results.parquet") for d, _ in slices], promote_options="default")
    out = Path(out)
    pq_path, _ = write_results(table.to_pylist(), out)
    figures = all_figures(pq_path, out / "figures")
    r = Results.read(pq_path)
    grid = [tuple(b) for b in first["grid"]]
    held, missing = coverage(slices)
    n_missing = len({b for b, reps in missing if reps is None})
    unfinished = [rec for _, rec in slices if rec["done"] < rec["cells"]]
    commits = sorted({c for _, rec in slices for c in _commits(rec)})
    models = list(dict.fromkeys(m for _, rec in slices for m in rec["models"]))
    lines = [f"# {env} — profile `{first['profile']}`, assembled from {len(slices)} slice(s)", "",
             f"Command: `{command}`  ",
             f"Grid: {len(grid)} blocks (agents × obs × regime); these slices hold {len(grid) - n_missing}"
             + (f"; **missing: {', '.join(describe_block(b, reps) for b, reps in missing)}** — the claims below "
                "use only the blocks (and replicates) held." if missing else "; the whole grid.")
             + "".join(f" **Unfinished: slice {rec['slice']} holds {rec['done']} of its {rec['cells']} cells** "
                       "(a run stopped or cut by `--budget-minutes`): its blocks enter the claims with the cells done."
                       for rec in unfinished), "",
             ("Code: every slice ran at commit `" + commits[0] + "`." if len(commits) == 1 else
              f"**Code: the slices ran at {len(commits)} different commits** ({', '.join(f'`{c}`' for c in commits)};"
              " see the table; `unrecorded`: an invocation logged before commits were): numbers of different slices,"
              " or of one slice's invocations, come from different code versions."), "",
             "| slice | blocks | cells done | core-min | wall min | commit | written (UTC) | report |",
             "|---|---|---|---|---|---|---|---|"]
    for d, rec in slices:
        blocks = "; ".join(describe_block(tuple(b), held_replicates(rec)).replace(" agents/", "/")
                           for b in rec["blocks"])
        lines.append(f"| {rec['slice']} | {blocks} | {rec['done']} of {rec['cells']} | {rec['core_minutes']} | "
                     f"{rec['wall_minutes']} | {', '.join(f'`{c}`' for c in _commits(rec))} | {rec['written_at']} | "
                     f"[report]({_rel(d / 'report.md', out)}) |")
    claims = [("C3 — graph error falls with σ", claim_c3(r)),
              ("C4 — adversarial error falls with σ; ICWM / R-ICWM lowest at high σ",
               claim_c4(r, models)),
              ("C5 — the graph–error association is σ's common cause", claim_c5(r))]
    lines += ["", "## Claims", "", "| claim | verdict |", "|---|---|"]
    lines += [f"| {t} | **{c['verdict']}** |" for t, c in claims]
    for t, c in claims:
        lines += ["", f"### {t}", "", c["text"], "", f"Verdict: **{c['verdict']}**."]
    if missing:
        lines += ["", "## Blocks not run: their cost", "",
                  *_not_run(env, first["profile"], profile_file, held, missing, [d for d, _ in slices])]
    lines += ["", "## Baselines", "", baseline_section(r), "", "## Coverage", "", coverage_section(r)]
    for d, rec in slices:                            # each slice's analyses, as that slice's run wrote them
        for md in sorted(d.glob("*.md")):
            if md.name in ("report.md", "NOTES.md", "README.md"):
                continue
            body = md.read_text().replace("\n## ", "\n### ")
            body = body[3:] if body.startswith("## ") else body
            body = body.replace("](figures/", f"]({_rel(d, out)}/figures/")   # the slice's own figures
            lines += ["", f"## Slice {rec['slice']}: {body.strip()}"]
    lines += ["", "## Figures", ""]
    lines += [f"![{name}](figures/{Path(fp).name})" for name, paths in figures.items() for fp in paths]
    lines += ["", "Every number and figure here is read from `results.parquet` (the slices' tables, concatenated).", ""]
    return atomic_write_text(out / "report.md", uniform_tables("\n".join(lines)))


BUDGET_MINUTES = 140
"""The budget of one run in the commands the report gives (a slice must fit 150 min)."""


def _not_run(env: str, profile: str, profile_file: Path | None, held: list, missing: list,
             folders: list[Path]) -> list[str]:
    """What each missing ``(block, replicates)`` costs at the held slices' measured rates (their
    ``rates.json``), per stage and per cell, and the commands that run it: the report's statement for
    blocks too long for this machine (two_door's high regime) as for those merely not run yet."""
    from icwm_mj.sweep.plan import build_plan, measured_rates, stage_costs
    from icwm_mj.sweep.profile import ProfileError, load_profile
    from icwm_mj.sweep.slices import describe_block

    def cells(block, reps):
        (a, o, g), more = block, {"use_replicates": sorted(reps)} if reps is not None else {}
        p = load_profile(env, profile, path=profile_file,
                         overrides={"agents": [a], "obs": [o], "use_regimes": [g], **more})
        return build_plan(p, experts={}).cells

    try:
        rates = measured_rates(folders)
        shared = {c.key for b, reps in held for c in cells(b, reps)}   # a block's truth and evaluation sets may be held
        costs = {(b, reps): stage_costs([c for c in cells(b, reps) if c.key not in shared], rates)
                 for b, reps in missing}
    except (ProfileError, ValueError) as err:
        return [f"Not estimated: {err}."]
    several = len({b[0] for b, _ in [*held, *missing]}) > 1
    lines = ["Estimated from the seconds per unit (transition, or training row × epoch × member) the held "
             "slices measured (`rates.json`): at the block's own agents and observation where a held slice "
             "measured them (another regime), else at its agents, else pooled over the held slices (a stage "
             "they did not measure is priced at the planner's default rate, marked *), for the cells a block "
             "does not share with a held one. Wall minutes assume perfect packing; the analyses "
             "(`--analysis all`) come on top, once the whole grid is done.", "",
             "| block | stage | cells | core-min per cell | core-min |", "|---|---|---|---|---|"]
    totals = {}
    for (b, reps), per in costs.items():
        name = describe_block(b, reps).replace(" agents/", "/")
        totals[(b, reps)] = sum(s["core_seconds"] for s in per.values()) / 60
        for st, s in per.items():
            lines.append(f"| {name} | {st}{'' if s['measured'] else ' *'} | {s['cells']} | "
                         f"{s['core_seconds'] / 60 / s['cells']:.3g} | {s['core_seconds'] / 60:.1f} |")
        lines.append(f"| {name} | **total** | {sum(s['cells'] for s in per.values())} | | "
                     f"**{totals[(b, reps)]:.0f}** |")
    lines += ["", "| block | core-min | wall min, 2 cores | budgeted runs (2 cores) | wall min, 16-core Ray cluster | "
              "command |", "|---|---|---|---|---|---|"]
    for (b, reps), total in totals.items():
        a, o, g = b
        cmd = (f"python -m experiments.run --env {env} --profile {profile}" + (f" --agents {a}" if several else "")
               + f" --obs {o} --regime {g}" + (f" --replicate {' '.join(map(str, sorted(reps)))}" if reps else ""))
        runs = max(1, math.ceil(total / 2 / BUDGET_MINUTES))
        lines.append(f"| {describe_block(b, reps).replace(' agents/', '/')} | {total:.0f} | {total / 2:.0f} | {runs} | "
                     f"{total / 16:.0f} | `{cmd} --budget-minutes {BUDGET_MINUTES}` (rerun until it exits 0), or "
                     f"`{cmd} --executor ray --address HOST:6379 --out /shared/runs` |")
    model = sum(per.get("model", {}).get("core_seconds", 0.0) for per in costs.values()) / 60
    if model:
        lines += ["", f"Model cells are {model / sum(totals.values()):.0%} of these estimates: on a machine with a "
                  "CUDA GPU, `--device cuda` trains them there (their keys do not change; each cell's `done.json` "
                  "records the device)."]
    return lines


def _commits(rec: dict) -> list[str]:
    """The commits a slice's cells were computed at (its invocations'; "unrecorded" for runs logged
    before the commit was recorded) and the one that wrote its table."""
    return list(dict.fromkeys([*rec.get("run_commits", []), rec["commit"]]))


def _rel(path: Path, start: Path) -> str:
    import os

    return os.path.relpath(path.resolve(), start.resolve())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m experiments.assemble", description=__doc__)
    ap.add_argument("--env", required=True, choices=("navigation", "give_way", "two_door"))
    ap.add_argument("--slices", nargs="+", required=True, type=Path,
                    help="slice folders (OUT/ENV/PROFILE/slices/NAME, or their committed copies)")
    ap.add_argument("--out", required=True, type=Path, help="where results.parquet, figures/ and report.md go")
    ap.add_argument("--profile-file", default=None, type=Path,
                    help="the profile TOML the slices were cut from (default experiments/profiles/ENV.toml)")
    args = ap.parse_args(argv)
    from icwm_mj.sweep.slices import AssembleError

    command = "python -m experiments.assemble " + " ".join(
        shlex.quote(a) for a in (argv if argv is not None else sys.argv[1:]))
    try:
        report = assemble(args.slices, args.out, args.env, command, profile_file=args.profile_file)
    except AssembleError as err:
        print(f"experiments.assemble: {err}", file=sys.stderr)
        return 2
    print(f"[assemble] report: {report}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
