"""The run index: every cell of a sweep by its human coordinates, mapped to its folder.

Cell folders are named by hash (``OUT/cells/STAGE/KEY``); ``OUT/ENV/PROFILE/index.csv`` lists
each cell's stage, grid tags (env, obs, agents, regime, replicate, σ, model, algorithm, eval set),
label, status and path, and :func:`select` resolves ``KEY=VALUE`` terms (or label substrings) to
those paths, as ``python -m experiments.run ... --where stage=dataset kind=train sigma=0.5``.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Iterable

from icwm_mj.io import atomic_write_text
from icwm_mj.sweep.cells import CellStore
from icwm_mj.sweep.plan import Plan

TAG_COLUMNS = ("env", "obs", "agents", "regime", "replicate", "sigma", "kind", "algorithm", "model", "mask")
COLUMNS = ("stage", *TAG_COLUMNS, "status", "label", "key", "path")


class WhereError(ValueError):
    """A ``--where`` term that names no column or matches no cell."""


def rows(plan: Plan, store: CellStore) -> list[dict[str, str]]:
    """One row per planned cell (tags missing from a stage are empty)."""
    out = []
    for c in plan.cells:
        row = {"stage": c.stage, **{k: _text(c.tags.get(k)) for k in TAG_COLUMNS}}
        row.update(status=store.status(c), label=c.label, key=c.key, path=str(store.path(c)))
        out.append(row)
    return out


def _text(v: object) -> str:
    return "" if v is None else str(v)


def write_index(plan: Plan, store: CellStore, out_dir: Path) -> Path:
    """``out_dir/index.csv`` (atomically), one row per cell of ``plan``."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=COLUMNS, lineterminator="\n")
    w.writeheader()
    w.writerows(rows(plan, store))
    return atomic_write_text(Path(out_dir) / "index.csv", buf.getvalue())


def _matches(row: dict[str, str], term: str) -> bool:
    if "=" not in term:
        return term in row["label"]
    col, value = term.split("=", 1)
    have = row[col]
    if have == value:
        return True
    try:                                    # sigma=0.5 matches 0.5; replicate=0 matches 0
        return have != "" and float(have) == float(value)
    except ValueError:
        return False


def select(index: Iterable[dict[str, str]], terms: Iterable[str]) -> list[dict[str, str]]:
    """The rows matching every term: ``COLUMN=VALUE`` (numbers compare by value) or a label substring.

    Raises :class:`WhereError` naming a term whose column is unknown or that matches nothing.
    """
    index, terms = list(index), list(terms)
    for t in terms:
        if "=" in t and t.split("=", 1)[0] not in COLUMNS:
            raise WhereError(f"--where {t!r}: unknown column {t.split('=', 1)[0]!r} "
                              f"(columns: {', '.join(COLUMNS)})")
    hits = [r for r in index if all(_matches(r, t) for t in terms)]
    if not hits:
        raise WhereError(f"--where {' '.join(terms)}: no cell matches")
    return hits


def table(index: list[dict[str, str]]) -> str:
    """The rows as aligned text (the columns some row fills, then status and path)."""
    cols = [c for c in ("stage", *TAG_COLUMNS) if any(r[c] for r in index)] + ["status", "path"]
    width = {c: max(len(c), *(len(r[c]) for r in index)) for c in cols}
    lines = ["  ".join(c.ljust(width[c]) for c in cols)]
    lines += ["  ".join(r[c].ljust(width[c]) for c in cols) for r in index]
    return "\n".join(line.rstrip() for line in lines)

