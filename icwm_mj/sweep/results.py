"""The one tidy results table of a sweep (``results.parquet`` + ``results.csv``) and its reader.

One row per (cell, evaluation set, metric): ``row_kind`` says which cell made it:

* ``model`` rows — an evaluate cell: one row per ensemble member (``seed`` = base seed + member;
  ``member`` = -1 is the ensemble mean), evaluation set and ``metric`` in
  :data:`MODEL_METRICS`; ``persistence`` and ``linear`` hold the same metric for the two
  baselines fitted on the same training dataset and scored on the same evaluation set.
  ``graph_*`` are the scores of the dataset's ``graph_algorithm`` (the mask the masked models
  get; for AWM the graph of its training data, which it never sees: the C5 control), read from
  the ``score`` cell of that discovery cell.
* ``discovery`` rows — a ``score`` cell (a discovery cell's graph against the ground truth):
  ``mask`` is the algorithm, ``metric`` a graph metric, ``cell`` the score cell.
* ``coverage`` rows — a ``baseline`` cell: the median / 90th percentile (``nn_distance_median`` /
  ``_p90``) over an evaluation set's states of the standardized distance to the nearest training state.
* ``analysis:NAME`` rows — appended by analyses through :class:`icwm_mj.sweep.SweepContext`.

Metrics: ``mse`` (Σ over dims, mean over transitions), ``delta_variance`` (MSE / Var of the
evaluation set's next states, = 1 − R²), ``rel_sigma05`` (RSE: MSE / MSE of the same model,
seed and set trained at σ = 0.5, minus 1; NaN where that model has no σ = 0.5 cell),
``persistence_ratio`` (MSE / MSE of ŝ_{t+1} = s_t: < 1 beats "nothing moves").
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from icwm_mj.io import atomic_write_bytes
from icwm_mj.sweep.cells import CellStore
from icwm_mj.sweep.plan import Plan

MODEL_METRICS = ("mse", "delta_variance", "rel_sigma05", "persistence_ratio")
GRAPH_METRICS = ("normalized_spectral", "normalized_spectral_definite", "normalized_spectral_possible",
                 "normalized_spectral_stratified", "shd", "shd_definite", "shd_possible", "shd_stratified",
                 "l1_shd", "frobenius", "auroc", "auroc_definite", "auroc_possible", "average_precision")
"""Graph scores in the table: against the truth's ``typical`` graph (no suffix), ``definite`` (the entries
that act in some but under half of the states left out), ``possible`` (every edge that ever acted) and
``stratified`` (free-motion edges, those typical only under contact / at walls left out).
Binary Frobenius (= √SHD) and the binary spectral distance are not repeated here."""

SCHEMA = pa.schema([
    ("row_kind", pa.string()), ("env", pa.string()), ("obs", pa.string()), ("agents", pa.int64()),
    ("regime", pa.string()), ("replicate", pa.int64()), ("transitions", pa.int64()), ("sigma", pa.float64()),
    ("model", pa.string()), ("mask", pa.string()), ("seed", pa.int64()), ("member", pa.int64()),
    ("eval_set", pa.string()), ("metric", pa.string()), ("value", pa.float64()),
    ("persistence", pa.float64()), ("linear", pa.float64()), ("graph_algorithm", pa.string()),
    ("graph_error", pa.float64()), ("graph_shd", pa.float64()), ("graph_auroc", pa.float64()),
    ("graph_ap", pa.float64()), ("n", pa.int64()), ("cell", pa.string()), ("dataset", pa.string()),
    ("analysis", pa.string()), ("extra", pa.string()),
])
COLUMNS = tuple(SCHEMA.names)


def _json(path: Path) -> Any:
    return json.loads(path.read_text())


def _row(**kw: Any) -> dict[str, Any]:
    row = {c: None for c in COLUMNS}
    unknown = set(kw) - set(COLUMNS)
    if unknown:
        raise KeyError(f"results row: unknown columns {sorted(unknown)}")
    row.update(kw)
    for k, v in row.items():
        if isinstance(v, float) and not math.isfinite(v):
            row[k] = None if math.isnan(v) else v
    return row


def build_rows(plan: Plan, store: CellStore) -> list[dict[str, Any]]:
    """All rows of the finished cells of ``plan`` (unfinished ones are simply absent)."""
    p = plan.profile
    rows: list[dict[str, Any]] = []
    scores: dict[tuple[str, str], dict] = {}          # (dataset key, algorithm) -> graph scores
    for c in plan.select("score"):
        if not store.is_done(c):
            continue
        s = _json(store.path(c) / "scores.json")
        dkey = plan[c.inputs["discovery"]].inputs["data"]
        scores[(dkey, c.tags["algorithm"])] = s
        t = c.tags
        for m in GRAPH_METRICS:
            if m in s and s[m] is not None:
                rows.append(_row(row_kind="discovery", env=t["env"], obs=t["obs"], agents=t["agents"],
                                 regime=t["regime"], replicate=t["replicate"], transitions=t["transitions"],
                                 sigma=t["sigma"], mask=t["algorithm"], metric=m, value=float(s[m]),
                                 cell=c.key, dataset=dkey))
    base: dict[tuple[str, str, str], dict] = {}       # (dataset key, eval set, baseline) -> row
    for c in plan.select("baseline"):
        if store.is_done(c):
            t = c.tags
            for r in _json(store.path(c) / "rows.json"):
                base[(c.inputs["train"], r["eval_set"], r["baseline"])] = r
                if r["baseline"] == "coverage":
                    for m in ("median", "p90"):
                        rows.append(_row(row_kind="coverage", env=t["env"], obs=t["obs"], agents=t["agents"],
                                         regime=t["regime"], replicate=t["replicate"], transitions=t["transitions"],
                                         sigma=t["sigma"], eval_set=r["eval_set"], metric=f"nn_distance_{m}",
                                         value=float(r[m]), n=r["n"], cell=c.key, dataset=c.inputs["train"],
                                         extra=json.dumps({"columns": r["columns"]})))
    evals = []
    for c in plan.select("evaluate"):
        if store.is_done(c):
            model_cell = plan[c.inputs["model"]]
            for r in _json(store.path(c) / "rows.json"):
                evals.append((c, model_cell, r))
    # σ = 0.5 references for rel_sigma05: same (obs, agents, regime, replicate, model, seed, set)
    ref: dict[tuple, float] = {}
    for c, _mc, r in evals:
        t = c.tags
        if t["sigma"] == 0.5:
            ref[(t["obs"], t["agents"], t["regime"], t["replicate"], t["model"], r["member"], r["eval_set"])] = r["mse"]
    base_ref: dict[tuple, float] = {}
    for (dkey, es, bname), r in base.items():
        if bname != "coverage" and dkey in plan and plan[dkey].tags.get("sigma") == 0.5:
            t = plan[dkey].tags
            base_ref[(t["obs"], t["agents"], t["regime"], t["replicate"], bname, es)] = r["mse"]
    for c, mc, r in evals:
        t = c.tags
        dkey = mc.inputs["train"]
        g = scores.get((dkey, p.model_mask), {})
        bp = base.get((dkey, r["eval_set"], "persistence"))
        bl = base.get((dkey, r["eval_set"], "linear"))
        k = (t["obs"], t["agents"], t["regime"], t["replicate"], t["model"], r["member"], r["eval_set"])
        rm = ref.get(k)
        rel = r["mse"] / rm - 1 if rm else float("nan")

        def brel(b, name, t=t, r=r):   # called within this iteration only: binds its t and r
            if b is None:
                return None
            ref_b = base_ref.get((t["obs"], t["agents"], t["regime"], t["replicate"], name, r["eval_set"]))
            return b["mse"] / ref_b - 1 if ref_b else None

        values = {
            "mse": (r["mse"], bp and bp["mse"], bl and bl["mse"]),
            "delta_variance": (r["delta_variance"], bp and bp["delta_variance"], bl and bl["delta_variance"]),
            "rel_sigma05": (rel, brel(bp, "persistence"), brel(bl, "linear")),
            "persistence_ratio": (r["mse"] / bp["mse"] if bp and bp["mse"] > 0 else None, 1.0 if bp else None,
                                  bl["mse"] / bp["mse"] if bp and bl and bp["mse"] > 0 else None),
        }
        for metric, (v, vp, vl) in values.items():
            rows.append(_row(row_kind="model", env=t["env"], obs=t["obs"], agents=t["agents"], regime=t["regime"],
                             replicate=t["replicate"], transitions=t["transitions"], sigma=t["sigma"],
                             model=t["model"], mask=t["mask"], seed=r["seed"], member=r["member"],
                             eval_set=r["eval_set"], metric=metric, value=v, persistence=vp, linear=vl,
                             graph_algorithm=p.model_mask, graph_error=g.get("normalized_spectral"),
                             graph_shd=g.get("shd"), graph_auroc=g.get("auroc"), graph_ap=g.get("average_precision"),
                             n=r["n"], cell=c.key, dataset=dkey))
    return rows


def to_table(rows: Iterable[dict[str, Any]]) -> pa.Table:
    rows = [_row(**r) if set(r) != set(COLUMNS) else r for r in rows]
    return pa.Table.from_pylist(rows, schema=SCHEMA)


def write_results(rows: list[dict[str, Any]], out_dir: str | Path) -> tuple[Path, Path]:
    """Write ``results.parquet`` and ``results.csv`` into ``out_dir`` (atomically); rows sorted."""
    out_dir = Path(out_dir)
    key = ("row_kind", "obs", "agents", "regime", "replicate", "sigma", "model", "mask", "eval_set", "metric",
           "member", "analysis")
    rows = sorted(rows, key=lambda r: tuple("" if r.get(k) is None else str(r.get(k)) for k in key))
    table = to_table(rows)
    sink = pa.BufferOutputStream()
    pq.write_table(table, sink, compression="zstd")
    pq_path = atomic_write_bytes(out_dir / "results.parquet", sink.getvalue().to_pybytes())
    sink = pa.BufferOutputStream()
    pacsv.write_csv(table, sink)
    csv_path = atomic_write_bytes(out_dir / "results.csv", sink.getvalue().to_pybytes())
    return pq_path, csv_path


class Results:
    """The results table as numpy columns, with simple selection (every figure reads through this).

    >>> r = Results.read("runs/give_way/paper/results.parquet")
    >>> adv = r.where(row_kind="model", eval_set="adversarial", metric="delta_variance")
    >>> adv["value"], adv["sigma"]
    """

    def __init__(self, columns: dict[str, np.ndarray]) -> None:
        self.columns = columns

    @classmethod
    def read(cls, path: str | Path) -> "Results":
        return cls.from_table(pq.read_table(path))

    @classmethod
    def from_table(cls, table: pa.Table) -> "Results":
        cols = {}
        for name in table.column_names:
            col = table.column(name)
            if pa.types.is_floating(col.type):
                cols[name] = np.asarray(col.to_numpy(zero_copy_only=False), dtype=float)
            elif pa.types.is_integer(col.type):
                cols[name] = np.asarray([-999 if v is None else v for v in col.to_pylist()], dtype=np.int64)
            else:
                cols[name] = np.asarray(["" if v is None else v for v in col.to_pylist()], dtype=object)
        return cls(cols)

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def where(self, **eq: Any) -> "Results":
        keep = np.ones(len(self), bool)
        for k, v in eq.items():
            col = self.columns[k]
            if isinstance(v, (list, tuple, set)):
                keep &= np.isin(col, list(v))
            else:
                keep &= col == v
        return Results({k: c[keep] for k, c in self.columns.items()})

    def mask(self, keep: np.ndarray) -> "Results":
        return Results({k: c[keep] for k, c in self.columns.items()})

    def unique(self, name: str) -> list:
        vals = [v for v in self.columns[name]
                if v is not None and v != "" and not (isinstance(v, float) and np.isnan(v))]
        return sorted(set(vals), key=lambda x: (str(type(x)), x))

    def groups(self, *names: str):
        """Yield ``(key tuple, sub-Results)`` for each combination of ``names`` present."""
        out = defaultdict(list)
        for i in range(len(self)):
            out[tuple(self.columns[n][i] for n in names)].append(i)
        for key in sorted(out, key=lambda k: tuple(str(x) for x in k)):
            yield key, self.mask(np.asarray(out[key]))
