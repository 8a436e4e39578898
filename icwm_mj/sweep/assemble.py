"""An env's whole-grid report from the tables of its slices.

A paper grid too long for one sitting runs as slices (``experiments.run --agents 3 --obs full``...):
each writes its outputs to ``OUT/ENV/PROFILE/slices/NAME/`` with a ``slice.json`` saying which part
of the grid it holds, at which commit, when and how long it ran. :func:`assemble` concatenates the
slices' ``results.parquet``, draws the figures, tests the claims on the pooled rows and writes a
report that says which slices it holds, which of the grid's (agents, obs, regime) blocks are still
missing, and whether the slices ran at different code versions.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

SLICE_FILE = "slice.json"
FILTERS = ("agents", "obs", "regime")


class AssembleError(ValueError):
    """A folder that is not a slice, or slices that do not belong together (names the field)."""


def slice_name(filters: dict[str, list | None]) -> str | None:
    """``agents=3,obs=full`` from the CLI filters (None where nothing is restricted)."""
    parts = [f"{k}={'+'.join(map(str, v))}" for k, v in filters.items() if v]
    return ",".join(parts) or None


def _blocks(p) -> list[list]:
    return [[a, o, g.name] for a in p.agents for o in p.obs for g in p.regimes]


def write_slice_record(out_dir: Path, *, plan, store, runs: list[dict], command: str, whole) -> Path:
    """``out_dir/slice.json``: the slice's (agents, obs, regime) blocks and those of the ``whole``
    profile it is cut from, its cells done, commit and wall time."""
    from icwm_mj.io import atomic_write_text
    from icwm_mj.sweep.report import _git_commit, stage_times

    p = plan.profile
    times = stage_times(plan, store)
    rec = {"env": p.env, "profile": p.name, "slice": out_dir.name,
           "blocks": _blocks(p), "grid": _blocks(whole), "models": list(p.models),
           "cells": sum(t["cells"] for t in times.values()), "done": sum(t["done"] for t in times.values()),
           "core_minutes": round(sum(t["seconds"] for t in times.values()) / 60, 1),
           "wall_minutes": round(sum(x.get("wall_seconds", 0.0) for x in runs) / 60, 1),
           "commit": _git_commit(), "written_at": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           "command": command}
    return atomic_write_text(out_dir / SLICE_FILE, json.dumps(rec, indent=1))


def read_slices(folders: list[Path], env: str) -> list[tuple[Path, dict[str, Any]]]:
    """Each folder's ``slice.json``, checked: one env and profile, no grid block held twice."""
    out, seen = [], {}
    for d in map(Path, folders):
        f = d / SLICE_FILE
        if not f.is_file() or not (d / "results.parquet").is_file():
            raise AssembleError(f"--slices: {d} is not a slice folder (needs {SLICE_FILE} and results.parquet)")
        rec = json.loads(f.read_text())
        if rec["env"] != env:
            raise AssembleError(f"--slices: {d} is env {rec['env']!r}, not {env!r}")
        for k in ("profile", "grid"):
            if out and rec[k] != out[0][1][k]:
                raise AssembleError(f"--slices: {d} has {k} {rec[k]!r}, {out[0][0]} has {out[0][1][k]!r}")
        for b in map(tuple, rec["blocks"]):
            if b in seen:
                raise AssembleError(f"--slices: block agents={b[0]} obs={b[1]} regime={b[2]} is in both "
                                    f"{seen[b]} and {d}")
            seen[b] = d
        out.append((d, rec))
    if not out:
        raise AssembleError("--slices: no slice folders given")
    return out


def assemble(folders: list[Path], out: Path, env: str, command: str) -> Path:
    """Write ``out/results.parquet|csv``, ``out/figures/`` and ``out/report.md``; returns the report."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from icwm_mj.io import atomic_write_text
    from icwm_mj.sweep.report import baseline_section, claim_c3, claim_c4, claim_c5, coverage_section, uniform_tables
    from icwm_mj.sweep.results import Results, write_results
    from icwm_mj.viz.sweep import all_figures

    slices = read_slices(folders, env)
    first = slices[0][1]
    table = pa.concat_tables([pq.read_table(d / "results.parquet") for d, _ in slices], promote_options="default")
    out = Path(out)
    pq_path, _ = write_results(table.to_pylist(), out)
    figures = all_figures(pq_path, out / "figures")
    r = Results.read(pq_path)
    grid = [tuple(b) for b in first["grid"]]
    held = {tuple(b) for _, rec in slices for b in rec["blocks"]}
    missing = [b for b in grid if b not in held]
    commits = sorted({rec["commit"] for _, rec in slices})
    models = list(dict.fromkeys(m for _, rec in slices for m in rec["models"]))
    lines = [f"# {env} — profile `{first['profile']}`, assembled from {len(slices)} slice(s)", "",
             f"Command: `{command}`  ",
             f"Grid: {len(grid)} blocks (agents × obs × regime); these slices hold {len(grid) - len(missing)}"
             + (f"; **missing: {', '.join(f'{a} agents/{o}/{g}' for a, o, g in missing)}** — the claims below use "
                "only the blocks held." if missing else "; the whole grid."), "",
             ("Code: every slice ran at commit `" + commits[0] + "`." if len(commits) == 1 else
              f"**Code: the slices ran at {len(commits)} different commits** ({', '.join(f'`{c}`' for c in commits)};"
              " see the table): numbers of different slices come from different code versions."), "",
             "| slice | blocks | cells done | core-min | wall min | commit | written (UTC) | report |",
             "|---|---|---|---|---|---|---|---|"]
    for d, rec in slices:
        blocks = "; ".join(f"{a}/{o}/{g}" for a, o, g in rec["blocks"])
        lines.append(f"| {rec['slice']} | {blocks} | {rec['done']} of {rec['cells']} | {rec['core_minutes']} | "
                     f"{rec['wall_minutes']} | `{rec['commit']}` | {rec['written_at']} | "
                     f"[report]({_rel(d / 'report.md', out)}) |")
    claims = [("C3 — graph error falls with σ", claim_c3(r)),
              ("C4 — adversarial error falls with σ; ICWM / R-ICWM lowest at high σ",
               claim_c4(r, models)),
              ("C5 — the graph–error association is σ's common cause", claim_c5(r))]
    lines += ["", "## Claims", "", "| claim | verdict |", "|---|---|"]
    lines += [f"| {t} | **{c['verdict']}** |" for t, c in claims]
    for t, c in claims:
        lines += ["", f"### {t}", "", c["text"], "", f"Verdict: **{c['verdict']}**."]
    lines += ["", "## Baselines", "", baseline_section(r), "", "## Coverage", "", coverage_section(r)]
    for d, rec in slices:                            # each slice's analyses, as that slice's run wrote them
        for md in sorted(d.glob("*.md")):
            if md.name in ("report.md", "NOTES.md", "README.md"):
                continue
            body = md.read_text().replace("\n## ", "\n### ")
            body = body[3:] if body.startswith("## ") else body
            lines += ["", f"## Slice {rec['slice']}: {body.strip()}"]
    lines += ["", "## Figures", ""]
    lines += [f"![{name}](figures/{Path(fp).name})" for name, paths in figures.items() for fp in paths]
    lines += ["", "Every number and figure here is read from `results.parquet` (the slices' tables, concatenated).", ""]
    return atomic_write_text(out / "report.md", uniform_tables("\n".join(lines)))


def _rel(path: Path, start: Path) -> str:
    import os

    return os.path.relpath(path.resolve(), start.resolve())
