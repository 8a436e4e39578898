"""The out-of-distribution analyses of a finished sweep (issue 13), one module per analysis, run by
``python -m experiments.run --env ENV --profile P --analysis NAME|all`` or ``python -m experiments.analyses``.

``ANALYSES[name](ctx, opts)`` takes the pipeline's :class:`icwm_mj.sweep.context.SweepContext` and an
:class:`AnalysisOptions` (the σ subsets and replicates it covers), reads the sweep's frozen datasets,
masks, models and ground truth through the context, does its own work in cached, content-addressed
analysis cells (``ctx.run_cell``: a rerun computes only what is missing), adds its rows to the results
table, writes its figures to ``ctx.figures_dir`` and its tables (``NAME.csv``) and summary
(``NAME.json``) to ``ctx.results_dir``, every file named after the analysis. :func:`report_sections`
renders the summaries as Markdown, our numbers beside the paper's (:mod:`icwm_mj.evaluation.paper`).

* ``error-density`` (:mod:`.error_density`): per-cell error maps on the grid probes, r_z, BH-flagged cells.
* ``layout-shift`` (:mod:`.layout_shift`): the models on the shifted layouts; ρ_dyn, ρ_pos, Δ(x, y).
* ``mask-ablation`` (:mod:`.mask_ablation`): retrained under ground-truth, corrupted and dense masks.
* ``structure`` (:mod:`.structure`): graph error vs OOD error; σ conditioning, AWM placebo, matched pairs.
* ``uncertainty`` (:mod:`.uncertainty`): spine-and-cloud widths in vs out of distribution.
* ``interventions`` (:mod:`.interventions`): persistent random-action processes against uniform ζ.

The probes and error maps they share are :mod:`.maps`; their helpers :mod:`.common`.
"""

from __future__ import annotations

from typing import Any, Callable

from icwm_mj.analyses.common import DEFAULT_OPTIONS, SECTIONS, AnalysisOptions, load_summary, render_section
from icwm_mj.analyses.error_density import error_density
from icwm_mj.analyses.interventions import interventions
from icwm_mj.analyses.layout_shift import layout_shift
from icwm_mj.analyses.maps import map_cell, probe_cell
from icwm_mj.analyses.mask_ablation import mask_ablation
from icwm_mj.analyses.structure import structure
from icwm_mj.analyses.uncertainty import uncertainty
from icwm_mj.evaluation.error_density import load_maps

ANALYSES: dict[str, Callable[..., dict]] = {
    "error-density": error_density,
    "layout-shift": layout_shift,
    "mask-ablation": mask_ablation,
    "structure": structure,
    "uncertainty": uncertainty,
    "interventions": interventions,
}
"""``name -> analysis(ctx, opts=DEFAULT_OPTIONS) -> summary``; the report's sections follow this order."""


def report_sections(ctx: Any) -> str:
    """Markdown of every analysis that has run (its ``NAME.json`` in ``ctx.results_dir``): our numbers
    beside the paper's with the statistic and an agree / disagree / inconclusive verdict per claim."""
    parts = []
    for name in ANALYSES:
        if load_summary(ctx, name) is None:
            continue
        title, _ = SECTIONS[name]
        parts.append(f"## {title} (`--analysis {name}`)\n\n" + render_section(ctx, name))
    if parts and ctx.profile.name == "smoke":
        parts.insert(0, "> Smoke profile: tiny datasets, 3 epochs, coarse probes; the numbers below exercise the "
                        "pipeline and say nothing about the paper's claims.")
    return "\n\n".join(parts) + ("\n" if parts else "")


__all__ = ["ANALYSES", "DEFAULT_OPTIONS", "SECTIONS", "AnalysisOptions", "error_density", "interventions",
           "layout_shift", "load_maps", "map_cell", "mask_ablation", "probe_cell", "render_section",
           "report_sections", "structure", "uncertainty"]
