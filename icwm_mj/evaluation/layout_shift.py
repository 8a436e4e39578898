"""Generalization under layout shift (paper, Appendix "Generalization under layout shift").

The frozen models run on the grid probes of a shifted layout with the same protocol as on the
source layout (:mod:`icwm_mj.evaluation.error_density`). This module computes

* the generalization ratios ρ_dyn and ρ_pos (:func:`generalization_ratios`): the shifted layout's
  mean err over its mean err on the source layout, both averaged over the pinned-agent datasets;
* the cell correspondence between a shifted grid and the source grid (:func:`match_cells`) through
  the shift's inverse map (``Shift.to_source`` in :mod:`icwm_mj.scenes.shifts`), the per-cell
  surface Δ(x, y) = err_shifted - err_source on shared cells and the cells with no source counterpart (novel cells);
* the novel-cell analysis (:func:`novel_cell_summary`): median error on novel cells against the
  shared-cell median (Easy Give-Way's widened bay);
* region summaries (:func:`region_medians`) and the velocity-channel split
  (:func:`velocity_split`, :func:`training_speed_by_region`): R-ICWM - ICWM in log10 velocity error
  per give_way region against the median training speed of the agents in that region.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

from icwm_mj.evaluation.error_density import ErrorMap, give_way_regions
from icwm_mj.evaluation.metrics import MetricInputError
from icwm_mj.scenes.layout import Layout
from icwm_mj.scenes.shifts import SHIFTS, identity_map

REGIONS = ("wall", "connector", "notch")


# ---- ratios --------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ShiftRatios:
    """ρ = err_shifted / err_source on the dynamic dims and on the swept agent's position dims."""

    rho_dyn: float
    rho_pos: float
    err_source: float
    err_shifted: float
    err_pos_source: float
    err_pos_shifted: float


def generalization_ratios(source: Sequence[ErrorMap], shifted: Sequence[ErrorMap]) -> ShiftRatios:
    """ρ_dyn and ρ_pos, each a ratio of the dataset-averaged mean errors."""
    if not source or not shifted:
        raise MetricInputError("source/shifted: need at least one ErrorMap each")
    es, eh = np.mean([m.mean_err for m in source]), np.mean([m.mean_err for m in shifted])
    ps, ph = np.mean([m.mean_err_pos for m in source]), np.mean([m.mean_err_pos for m in shifted])
    if es <= 0 or ps <= 0:
        raise MetricInputError("source: mean error must be > 0 for a ratio")
    return ShiftRatios(float(eh / es), float(ph / ps), float(es), float(eh), float(ps), float(ph))


# ---- cell correspondence and Δ(x, y) --------------------------------------------------------------
def match_cells(source_centres: np.ndarray, shifted_centres: np.ndarray,
                to_source: Callable[[np.ndarray], np.ndarray], tol: float) -> np.ndarray:
    """``(k_shifted,)`` index of each shifted cell's source cell, -1 where none lies within ``tol``."""
    src = np.asarray(source_centres, dtype=np.float64).reshape(-1, 2)
    mapped = to_source(np.asarray(shifted_centres, dtype=np.float64).reshape(-1, 2))
    if len(src) == 0:
        return np.full(len(mapped), -1)
    d = np.abs(mapped[:, None, :] - src[None, :, :]).max(axis=2)
    best = d.argmin(axis=1)
    return np.where(d[np.arange(len(mapped)), best] <= tol, best, -1)


@dataclass(frozen=True)
class DeltaSurface:
    """Δ(x, y) of one model and shift, for one pinned-agent dataset.

    Attributes:
        centres: ``(k,)`` shifted-grid cell centres.
        delta: ``(k,)`` err_shifted - err_source on shared cells (NaN on novel cells).
        shifted: ``(k,)`` err on the shifted layout.
        novel: ``(k,)`` bool, no source cell corresponds.
        source_index: ``(k,)`` the matched source cell (-1 for novel).
    """

    centres: np.ndarray
    delta: np.ndarray
    shifted: np.ndarray
    novel: np.ndarray
    source_index: np.ndarray


def delta_surface(source: ErrorMap, shifted: ErrorMap, to_source: Callable[[np.ndarray], np.ndarray],
                  values: str = "err") -> DeltaSurface:
    """Cell-paired Δ = shifted - source of ``values`` (``err``, ``err_pos`` or ``err_vel``).

    A shifted cell is paired with the source cell nearest its inverse-mapped centre if that lies
    within 0.75 cells (the probe grid starts at ``bounds.lo``, so a reflected grid is offset by a
    fraction of a cell when the bounds are not a whole number of cells); shifted cells with no
    source cell that close are novel.
    """
    tol = 0.75 * max(source.grid.resolution, shifted.grid.resolution)   # the nearest cell, less than a cell away
    idx = match_cells(source.grid.centres, shifted.grid.centres, to_source, tol)
    sh = np.asarray(getattr(shifted, values), dtype=np.float64)
    src = np.asarray(getattr(source, values), dtype=np.float64)
    delta = np.where(idx >= 0, sh - src[np.maximum(idx, 0)], np.nan)
    return DeltaSurface(shifted.grid.centres, delta, sh, idx < 0, idx)


@dataclass(frozen=True)
class NovelCellSummary:
    """Error on the cells only the shifted layout reaches against the shared cells."""

    n_novel: int
    n_shared: int
    median_novel: float
    median_shared: float
    ratio: float
    share_above_5x: float


def novel_cell_summary(surface: DeltaSurface) -> NovelCellSummary:
    """Median shifted-layout error on novel vs shared cells, and the share of novel cells above
    five times the shared median."""
    nov, sh = surface.shifted[surface.novel], surface.shifted[~surface.novel]
    nov, sh = nov[np.isfinite(nov)], sh[np.isfinite(sh)]
    if sh.size == 0:
        raise MetricInputError("surface: no shared cells")
    ms = float(np.median(sh))
    if nov.size == 0:
        return NovelCellSummary(0, int(sh.size), float("nan"), ms, float("nan"), float("nan"))
    mn = float(np.median(nov))
    return NovelCellSummary(int(nov.size), int(sh.size), mn, ms, mn / ms if ms > 0 else float("inf"),
                            float(np.mean(nov > 5 * ms)))


def region_medians(values: np.ndarray, regions: np.ndarray) -> dict[str, float]:
    """Median of ``values`` per region label (NaN-free entries only; NaN when a region is empty)."""
    v = np.asarray(values, dtype=np.float64)
    out = {}
    for r in REGIONS:
        sel = v[(np.asarray(regions) == r) & np.isfinite(v)]
        out[r] = float(np.median(sel)) if sel.size else float("nan")
    return out


# ---- velocity channel ------------------------------------------------------------------------------
def training_speed_by_region(states: np.ndarray, schema, layout: Layout) -> dict[str, float]:
    """Median speed of the agents of training states ``(n, d)`` by the give_way region their
    centre lies in (NaN for a region no agent visited)."""
    speeds: dict[str, list[np.ndarray]] = {r: [] for r in REGIONS}
    s = np.asarray(states, dtype=np.float64)
    for i in range(layout.n_agents):
        pos = [schema.index(f"agent{i}.x"), schema.index(f"agent{i}.y")]
        vel = [schema.index(f"agent{i}.vx"), schema.index(f"agent{i}.vy")]
        lab = give_way_regions(layout, s[:, pos])
        sp = np.hypot(s[:, vel[0]], s[:, vel[1]])
        for r in REGIONS:
            speeds[r].append(sp[lab == r])
    return {r: (float(np.median(np.concatenate(v))) if sum(map(len, v)) else float("nan"))
            for r, v in speeds.items()}


def velocity_split(err_vel_a: np.ndarray, err_vel_b: np.ndarray, regions: np.ndarray,
                   floor: float = 1e-12) -> dict[str, float]:
    """Per region: median log10(err_vel of model a) - median log10(err_vel of model b) on the
    same cells (a = R-ICWM, b = ICWM: below zero means R-ICWM is better)."""
    a = np.log10(np.maximum(np.asarray(err_vel_a, dtype=np.float64), floor))
    b = np.log10(np.maximum(np.asarray(err_vel_b, dtype=np.float64), floor))
    if a.shape != b.shape:
        raise MetricInputError(f"err_vel_b: shape {b.shape} does not match err_vel_a {a.shape}")
    ma, mb = region_medians(a, regions), region_medians(b, regions)
    return {r: ma[r] - mb[r] for r in REGIONS}


def to_source_map(env: str, shift: str, source: Layout) -> Callable[[np.ndarray], np.ndarray]:
    """The map from shifted to source coordinates of a named shift (its ``Shift.to_source``;
    identity for a name the env does not know)."""
    known = SHIFTS.get(env, {}).get(shift)
    return (known.to_source if known is not None else identity_map)(source)


def region_labels(layout: Layout, centres: np.ndarray) -> np.ndarray:
    """give_way region labels of cells (an empty-string label for other envs)."""
    if layout.env == "give_way":
        return give_way_regions(layout, centres)
    return np.full(len(centres), "", dtype=object)


__all__ = ["DeltaSurface", "NovelCellSummary", "REGIONS", "ShiftRatios", "delta_surface",
           "generalization_ratios", "match_cells", "novel_cell_summary", "region_labels", "region_medians",
           "to_source_map", "training_speed_by_region", "velocity_split"]

