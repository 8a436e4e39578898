"""What an analysis gets: :class:`SweepContext`, the finished sweep of one env and profile.

``python -m experiments.run --env ENV --profile P --analysis NAME|all`` runs the sweep (or finds it
done), then calls ``icwm_mj.analyses.ANALYSES[NAME](ctx, opts)`` with a :class:`SweepContext`. An
analysis reads the frozen artifacts through the accessors below (never by path guessing) and does
its own work in *analysis cells*: content-addressed, cached, resumable exactly like the sweep's own
cells, so re-running an analysis only computes what is missing.

Typical analysis::

    def mask_ablation(ctx: SweepContext) -> None:
        for m in ctx.cells("model", model="icwm", obs="full"):
            def work(folder, config, inputs):          # runs once; its rows are cached
                model = ctx.model(m)
                adv = ctx.eval_set(m.tags["obs"], "adversarial", m.tags["agents"])
                ...
                return [{"metric": "ablation_ratio", "value": r, "sigma": m.tags["sigma"], ...}]
            ctx.run_cell("mask_ablation", {"corruption": "shuffle", "version": 1}, {"model": m.key}, work)

Rows returned by ``work`` use the columns of :data:`icwm_mj.sweep.results.COLUMNS` (unknown keys
go into the JSON column ``extra``); ``run_cell`` fills ``row_kind = "analysis:NAME"``, ``env`` and
``analysis``, and :meth:`SweepContext.finish` (called by experiments.run after all analyses) writes
them into the same ``results.parquet`` / ``results.csv`` as the sweep's rows. Figures of an analysis
go to ``ctx.figures_dir``; a Markdown section for the report can be added with
:meth:`SweepContext.add_report_section`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

from icwm_mj.io import atomic_write_text
from icwm_mj.sweep import stages
from icwm_mj.sweep.cells import Cell, CellStore, execute_cell
from icwm_mj.sweep.plan import Plan
from icwm_mj.sweep.profile import SweepProfile
from icwm_mj.sweep.results import COLUMNS

AnalysisWork = Callable[[Path, dict[str, Any], dict[str, Path]], list[dict[str, Any]]]


@dataclass
class SweepContext:
    """One env's sweep, handed to every analysis.

    Attributes:
        env: env name.
        profile: the resolved :class:`SweepProfile` (grid, training settings, ...).
        root: the cell store root (``--out``, default ``runs/``); cells live in ``root/cells``.
        out_dir: this run's output folder (``root/ENV/PROFILE``): results, figures, report.
        plan: the sweep's :class:`Plan` (``plan.cells``, ``plan.select(stage, **tags)``).
        store: the :class:`CellStore` (``store.path(cell)``, ``store.is_done(cell)``).
    """

    env: str
    profile: SweepProfile
    root: Path
    out_dir: Path
    plan: Plan
    store: CellStore
    rows: list[dict[str, Any]] = field(default_factory=list)
    report_sections: list[tuple[str, str]] = field(default_factory=list)
    cells_seen: int = 0

    # ---- where things go
    @property
    def results_dir(self) -> Path:
        """Folder of ``results.parquet`` / ``results.csv`` / ``report.md`` (= ``out_dir``)."""
        return self.out_dir

    @property
    def figures_dir(self) -> Path:
        d = self.out_dir / "figures"
        d.mkdir(parents=True, exist_ok=True)
        return d

    # ---- selecting cells
    def cells(self, stage: str | None = None, *, done: bool = True, **tags: Any) -> list[Cell]:
        """Cells of ``stage`` whose tags match (tags: env, obs, agents, regime, replicate, sigma,
        transitions, kind (dataset: train / adversarial / biased_optimal / random), algorithm
        (discovery, score), model and mask (model / evaluate)); only finished ones unless ``done=False``."""
        return [c for c in self.plan.select(stage, **tags) if not done or self.store.is_done(c)]

    def cell(self, key: str) -> Cell:
        return self.plan[key]

    def folder(self, cell: Cell | str) -> Path:
        """The cell's folder (its artifacts: see :mod:`icwm_mj.sweep.stages`)."""
        return self.store.path(self.plan[cell] if isinstance(cell, str) else cell)

    def _one(self, stage: str, **tags: Any) -> Cell:
        found = self.plan.select(stage, **tags)
        if len(found) != 1:
            raise KeyError(f"{stage} {tags}: {len(found)} cells match (need exactly 1)")
        return found[0]

    # ---- frozen artifacts
    def dataset(self, cell: Cell | str):
        """The :class:`icwm_mj.collect.Dataset` of a dataset cell (or of the ``train`` input of a
        model / discovery / baseline cell)."""
        c = self.plan[cell] if isinstance(cell, str) else cell
        if c.stage != "dataset":
            c = self.plan[c.inputs.get("train") or c.inputs["data"]]
        return stages.load_cell_dataset(self.folder(c))

    def train_dataset(self, obs: str, sigma: float, *, regime: str | None = None, agents: int | None = None,
                      replicate: int = 0):
        """The training dataset D^N_σ of (obs, σ, regime, agents) as a :class:`Dataset`."""
        return self.dataset(self._one("dataset", kind="train", obs=obs, sigma=float(sigma),
                                      regime=regime or self.profile.regimes[0].name,
                                      agents=agents or self.profile.agents[0], replicate=replicate))

    def eval_set(self, obs: str, kind: str, agents: int | None = None):
        """An evaluation set (``adversarial``, ``biased_optimal``, ``random``) as a :class:`Dataset`."""
        return self.dataset(self._one("dataset", kind=kind, obs=obs, agents=agents or self.profile.agents[0]))

    def truth(self, obs: str, agents: int | None = None):
        """The ground-truth :class:`icwm_mj.discovery.truth.CausalGraph` of (obs, agents)."""
        return stages.load_cell_truth(self.folder(self._one("truth", obs=obs, agents=agents or self.profile.agents[0])))

    def mask(self, cell: Cell | str):
        """The :class:`icwm_mj.discovery.LaggedMask` of a discovery cell, or the mask a model cell got."""
        c = self.plan[cell] if isinstance(cell, str) else cell
        if c.stage == "model":
            if "mask" not in c.inputs:
                raise KeyError(f"model cell {c.key} ({c.tags.get('model')}) has no mask")
            c = self.plan[c.inputs["mask"]]
        return stages.load_cell_mask(self.folder(c))

    def score_cell(self, cell: Cell | str) -> Cell:
        """The ``score`` cell of a discovery cell (its graph against the ground truth); a score
        cell is returned as is."""
        c = self.plan[cell] if isinstance(cell, str) else cell
        if c.stage == "score":
            return c
        found = [s for s in self.plan.select("score") if s.inputs["discovery"] == c.key]
        if len(found) != 1:
            raise KeyError(f"{c.stage} cell {c.key}: {len(found)} score cells (need exactly 1)")
        return found[0]

    def graph_scores(self, cell: Cell | str) -> dict[str, float]:
        """Graph metrics against the ground truth (``scores.json``) of a score cell, or of the
        score cell of a discovery cell."""
        return json.loads((self.folder(self.score_cell(cell)) / "scores.json").read_text())

    def model(self, cell: Cell | str, device: str = "cpu"):
        """The trained K-member :class:`icwm_mj.models.WorldModel` of a model cell
        (``predict`` = ensemble mean, ``predict_members`` = per seed; member k has seed ``seed + k``)."""
        c = self.plan[cell] if isinstance(cell, str) else cell
        return stages.load_cell_model(self.folder(c), device=device)

    def split(self, cell: Cell | str):
        """(fit, val) :class:`Transitions` of a model cell's training data, split as in training."""
        c = self.plan[cell] if isinstance(cell, str) else cell
        return stages.split_train_val(self.dataset(c).transitions(), c.config["val_fraction"])

    # ---- analysis cells
    def run_cell(self, name: str, config: dict[str, Any], inputs: dict[str, str], work: AnalysisWork,
                 label: str = "", tags: dict[str, Any] | None = None) -> list[dict[str, Any]]:
        """Run (or load from cache) the analysis cell ``analysis:NAME`` of ``config`` over the
        input cells ``inputs`` (role -> cell key) and append its rows to the results table.

        ``work(folder, config, input_folders)`` returns the rows (list of dicts); it may also
        write files (figures data, arrays) into ``folder``. The cell key hashes ``name``,
        ``config`` and the input keys, so change ``config`` (e.g. a ``version`` field) to force
        a recompute. A failing cell raises ``RuntimeError`` with the recorded error (its
        traceback is in the cell's ``failed.json``).
        """
        cell = Cell(f"analysis:{name}", dict(config), dict(inputs), label=label or name, tags=dict(tags or {}))

        def stage(c: Cell, folder: Path, ins: dict[str, Path]) -> dict[str, Any]:
            rows = work(folder, c.config, ins)
            atomic_write_text(folder / "rows.json", json.dumps(rows, indent=1, default=float))
            return {"rows": len(rows)}

        res = execute_cell(cell, self.root, stage)
        self.cells_seen += 1                       # one progress line per analysis cell
        took = (f"cached (computed in {res.get('seconds', 0.0):.0f} s)" if res["status"] == "cached"
                else f"{res['status']} in {res.get('seconds', 0.0):.0f} s")
        print(f"[analysis {name}] cell {self.cells_seen}: {took} ({label or name})", flush=True)
        if res["status"] == "failed":
            raise RuntimeError(f"analysis cell {name} {cell.key} failed: {res.get('error')}")
        rows = json.loads((self.store.path(cell) / "rows.json").read_text())
        self.add_rows(name, rows, cell=cell.key)
        return rows

    def add_rows(self, name: str, rows: list[dict[str, Any]], cell: str | None = None) -> None:
        """Append ``rows`` of analysis ``name`` to the results table (written by experiments.run)."""
        for r in rows:
            known = {k: v for k, v in r.items() if k in COLUMNS}
            extra = {k: v for k, v in r.items() if k not in COLUMNS}
            row = {"env": self.env, **known, "row_kind": f"analysis:{name}", "analysis": name}
            if cell and not row.get("cell"):
                row["cell"] = cell
            if extra:
                row["extra"] = json.dumps(extra, default=float, sort_keys=True)
            self.rows.append(row)

    def add_report_section(self, title: str, markdown: str) -> None:
        """A section appended to ``report.md`` (after the claims)."""
        self.report_sections.append((title, markdown))
