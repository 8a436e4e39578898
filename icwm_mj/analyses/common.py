"""What the analyses share: their options, the cached analysis cell, the coverage line, the summary
files (``NAME.json``, ``NAME.md``, the report section), model-cell selection and the Markdown helpers.

Every analysis module registers its report section with :func:`section`; :data:`SECTIONS` keeps
them in the order the package imports them (the report's order).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import math
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from icwm_mj.io import atomic_write_text
from icwm_mj.sweep.report import uniform_tables

VERSION = 1
"""Version of every analysis cell's config (bump it to recompute them all)."""
MODEL_ORDER = ("icwm", "icwm_matrix", "ricwm", "ricwm_matrix", "awm", "cvae", "focus", "bcwm")
NAMES = {"icwm": "ICWM", "ricwm": "R-ICWM", "icwm_matrix": "ICWM (matrix gate)",
         "ricwm_matrix": "R-ICWM (matrix gate)", "awm": "AWM", "cvae": "C-VAE", "focus": "FOCUS", "bcwm": "BC-WM",
         "persistence": "persistence", "linear": "linear"}


@dataclasses.dataclass(frozen=True)
class AnalysisOptions:
    """What one run of the analyses covers (``experiments.analyses`` / ``experiments.run`` flags).

    Attributes:
        fig_sigmas: σ values drawn in the map figures (the paper's rows); every σ of the sweep is tabulated.
        matrix_sigmas: σ at which the mask ablation is repeated with the matrix gate (first obs mode
            only) when the sweep has no matrix-gate models of its own (``icwm_matrix``); () skips it.
        uncertainty_sigmas: σ of the spine-and-cloud fits (σ = 0: FOCUS and BC-WM).
        ablation_sigmas: restrict the mask ablation's retraining to these σ (None: every σ of the sweep).
        replicates: use the models of the first this many replicates of each (obs, regime, σ) cell
            (None: all), counted within the replicates the run holds (``SweepProfile.replicate_ids``):
            the retraining and cloud fits cost per model cell.
    """

    fig_sigmas: tuple[float, ...] = (0.01, 0.5, 0.99)
    matrix_sigmas: tuple[float, ...] = (0.01, 0.5, 0.99)
    uncertainty_sigmas: tuple[float, ...] = (0.0, 0.01, 0.5, 0.99)
    ablation_sigmas: tuple[float, ...] | None = None
    replicates: int | None = None


DEFAULT_OPTIONS = AnalysisOptions()

SECTIONS: dict[str, tuple[str, Callable[[Any, dict], str]]] = {}
"""``name -> (title, render(ctx, summary) -> markdown)`` of every analysis, in report order."""


def section(name: str, title: str) -> Callable:
    """Register the decorated ``render(ctx, summary) -> str`` as analysis ``name``'s report section."""
    def register(fn: Callable[[Any, dict], str]) -> Callable[[Any, dict], str]:
        SECTIONS[name] = (title, fn)
        return fn

    return register


def analysis_settings(ctx) -> dict[str, Any]:
    """Probe and test sizes: the paper's for a sweep at the paper's cardinalities, else the smoke
    collect profile's (coarser grid, 4 transitions per cell) and smaller tests."""
    from icwm_mj.collect import PROFILES

    reg = ctx.profile.regimes[0]
    smoke = ctx.profile.name == "smoke" or bool(getattr(reg, "transitions", None))
    cp = PROFILES["smoke" if smoke else reg.collect_profile]
    # the cloud's autoregressive sampling costs ~1 ms per draw on a busy 2-core machine: the paper's
    # 1,000 draws of one transition become 200 draws of each of 24 (smoke: 50 of 8); the cloud trains
    # on at most 4,000 transitions for 15 epochs (early stopping, patience 5)
    return {"per_cell": cp.probe_per_cell, "coarsen": cp.probe_coarsen, "n_permutations": 100 if smoke else 500,
            "q": 0.05, "n_draws": 50 if smoke else 200, "n_id": 8 if smoke else 24,
            "n_ood": 8 if smoke else 24, "cloud_epochs": 3 if smoke else 15, "cloud_max_fit": 2000 if smoke else 4000}


def hidden_entries(model) -> dict[str, str]:
    """The config entry of an analysis cell on a model trained with hidden values (partial
    observation): its errors run over the observed entries only, and its key differs from the
    cells computed before they did; ``{}`` for full observation (keys unchanged)."""
    return {"errors": "observed entries"} if model.tags.get("obs") == "partial" else {}


def missing_of(config: dict) -> float | None:
    """The MISSING sentinel for an analysis cell marked by :func:`hidden_entries`, else None."""
    from icwm_mj.envs.schema import MISSING

    return MISSING if config.get("errors") == "observed entries" else None


def analysis_cell(name: str, config: dict, inputs: dict):
    from icwm_mj.sweep.cells import Cell

    return Cell(f"analysis:{name}", dict(config), dict(inputs))


def run_cached(ctx, name: str, config: dict, inputs: dict, work: Callable, label: str = "", tags: dict | None = None):
    """Run the cached analysis cell; returns (rows, folder)."""
    rows = ctx.run_cell(name, config, inputs, work, label=label or name, tags=tags)
    return rows, ctx.store.path(analysis_cell(name, config, inputs))


def as_float(x: Any) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        return float("nan")
    return v


def write_csv(path: Path, rows: Sequence[dict]) -> None:
    if not rows:
        atomic_write_text(path, "")
        return
    keys = list(dict.fromkeys(k for r in rows for k in r))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=keys)
    w.writeheader()
    w.writerows(rows)
    atomic_write_text(path, buf.getvalue())


def _coverage(ctx, opts: AnalysisOptions) -> str:
    """Which of the sweep's model cells were finished when the analysis ran."""
    allm = ctx.cells("model", done=False)
    done = ctx.cells("model")
    groups = sorted({(c.tags["obs"], c.tags["regime"]) for c in done})
    parts = [f"{o}/{r}: σ = "
             f"""{', '.join(f'{x:g}' for x in sorted({c.tags['sigma'] for c in done
                                                      if (c.tags['obs'], c.tags['regime']) == (o, r)}))}"""
             for o, r in groups]
    return (f"*Coverage: {len(done)} of the sweep's {len(allm)} model cells were finished "
            f"({'; '.join(parts) or 'none'}); profile `{ctx.profile.name}`"
            + (f"; this analysis uses the models of replicate(s) {_used(ctx, opts)} of each cell"
               if opts.replicates is not None else "") + ".*")


def _used(ctx, opts: AnalysisOptions) -> str:
    """``0``, ``0–2`` or ``3, 5``: the replicates ``opts.replicates`` selects."""
    ids = ctx.profile.replicate_ids[:opts.replicates]
    return f"{ids[0]}–{ids[-1]}" if len(ids) > 1 and list(ids) == list(range(ids[0], ids[-1] + 1)) else \
        ", ".join(map(str, ids))


def write_summary(ctx, name: str, summary: dict, opts: AnalysisOptions) -> None:
    """Write ``NAME.json`` and ``NAME.md`` (its report section) and hand the section to the context
    (``report.md``)."""
    summary["coverage"] = _coverage(ctx, opts)
    atomic_write_text(ctx.results_dir / f"{name}.json", json.dumps(summary, indent=1, default=_jsonable))
    text = render_section(ctx, name)
    if hasattr(ctx, "add_report_section"):
        title, _ = SECTIONS[name]
        ctx.add_report_section(f"{title} (`--analysis {name}`)", text)


def render_section(ctx, name: str) -> str:
    """The Markdown section of analysis ``name`` from its ``NAME.json``; also written to ``NAME.md``."""
    title, fn = SECTIONS[name]
    s = json.loads((ctx.results_dir / f"{name}.json").read_text())
    cov = s.get("coverage", "*Coverage: the models listed are the sweep's cells finished when the analysis ran.*")
    text = cov + "\n\n" + fn(ctx, s)
    atomic_write_text(ctx.results_dir / f"{name}.md", uniform_tables(f"## {title} (`--analysis {name}`)\n\n{text}\n"))
    return text


def _jsonable(o: Any) -> Any:
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer)):
        return o.item()
    if dataclasses.is_dataclass(o):
        return dataclasses.asdict(o)
    return str(o)


def model_cells(ctx, opts: AnalysisOptions, **tags) -> list:
    """The sweep's finished model cells matching ``tags`` (of the first ``opts.replicates`` replicates),
    in report order."""
    used = None if opts.replicates is None else set(ctx.profile.replicate_ids[:opts.replicates])
    cells = [c for c in ctx.cells("model", **tags) if used is None or c.tags.get("replicate", 0) in used]
    return sorted(cells, key=lambda c: (c.tags["obs"], c.tags["regime"], c.tags.get("replicate", 0),
                                        MODEL_ORDER.index(c.tags["model"]) if c.tags["model"] in MODEL_ORDER else 99,
                                        c.tags["sigma"]))


def eval_inputs(ctx, obs: str, agents: int) -> dict[str, str]:
    out = {}
    for kind in ctx.profile.eval_sets:
        found = ctx.cells("dataset", kind=kind, obs=obs, agents=agents)
        if found:
            out[kind] = found[0].key
    return out


def base_layout(env: str, agents: int):
    from icwm_mj.envs.registry import resolve_layout

    return resolve_layout(env, None, agents)


def shifted_layout(env: str, agents: int, shift: str | None):
    from icwm_mj.scenes.shifts import SHIFTS

    base = base_layout(env, agents)
    return base if shift is None else SHIFTS[env][shift](base)


def shift_names(env: str) -> list[str]:
    from icwm_mj.scenes.shifts import SHIFTS

    return list(SHIFTS.get(env, {}))


def row_base(m) -> dict[str, Any]:
    t = m.tags
    return {"obs": t["obs"], "agents": t["agents"], "regime": t["regime"], "replicate": t.get("replicate", 0),
            "sigma": float(t["sigma"]), "model": t["model"], "mask": t.get("mask"), "dataset": m.inputs.get("train"),
            "cell": m.key}


def sigma_label(s: float) -> str:
    return f"σ={s:g}"


def load_summary(ctx, name: str) -> dict | None:
    p = ctx.results_dir / f"{name}.json"
    return json.loads(p.read_text()) if p.exists() else None


def verdict(ok: bool | None) -> str:
    return {True: "**agree**", False: "**disagree**", None: "**inconclusive**"}[ok]


def figure_lines(figures: list[str], captions: dict[str, str] | str) -> list[str]:
    """Markdown for each figure file: the image, then its caption line (``captions`` by file name, or one
    caption for every figure)."""
    lines: list[str] = []
    for f in figures:
        cap = captions.get(f, "") if isinstance(captions, dict) else captions
        lines += ["", f"![{f}](figures/{f})", "", f"*Figure ({f}): {cap}*"]
    return lines


def in_range(v: float, lo: float, hi: float, slack: float = 0.0) -> bool | None:
    if not math.isfinite(v):
        return None
    return lo * (1 - slack) <= v <= hi * (1 + slack)


def md_table(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(str(c) for c in r) + " |" for r in rows]
    return "\n".join(out)

