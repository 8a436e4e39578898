"""Spatial error density from the grid probes (paper, Appendix "World-Model Spatial Error Density").

A grid probe (:mod:`icwm_mj.collect.probes`) pins one agent on its goal and starts ``per_cell``
one-step transitions at the centre of every reachable cell for the swept agent. For a frozen world
model this module turns the probe into

* the per-cell error ``err`` of Eq. (err-dyn): the mean over the cell's transitions of the squared
  residual on the dynamic dimensions, each divided by its marginal std (the training targets'),
  :func:`cell_errors`;
* the a-priori interaction zone (:func:`interaction_zone`): give_way's bay (the swept agent's disc
  reaches out of the corridor), navigation's pinned-agent lidar disc, two_door's corridor by the
  closed door;
* the zone in/out ratio ``r_z`` with a one-sided Mann-Whitney test of the zone's cells against a
  size-matched, seeded pool of outside cells (:func:`zone_statistics`);
* per-cell MMD permutation tests of the model's next-state sample against the simulator's (both
  standardized on the dynamic dimensions), BH-FDR corrected (:func:`flag_cells`): a flagged cell is
  one where the model's predicted next-state distribution differs from the true one.

Everything here works on plain arrays; :class:`ProbeGrid` reads the cell bookkeeping out of a probe
dataset's manifest.
"""

from __future__ import annotations

import io
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping, Sequence

import numpy as np

from icwm_mj.evaluation.metrics import (
    MetricInputError,
    benjamini_hochberg,
    mmd_permutation_test,
    normalized_error,
    observed,
    zone_ratio_test,
)
from icwm_mj.scenes.layout import Layout

DYNAMIC_TAGS = ("position", "velocity")


@dataclass(frozen=True)
class ProbeGrid:
    """The cells of one probe dataset.

    Attributes:
        centres: ``(k, 2)`` cell centres (x, y) of the swept agent.
        cells: ``(k, 2)`` grid indices (iy, ix).
        grid_shape: (ny, nx) of the reachable grid.
        resolution: cell size (m).
        per_cell: transitions per cell; transition ``e`` lies in cell ``e // per_cell``.
        pinned, sweep: the pinned and the swept agent.
        pin_position: ``(2,)`` where the pinned agent is held.
    """

    centres: np.ndarray
    cells: np.ndarray
    grid_shape: tuple[int, int]
    resolution: float
    per_cell: int
    pinned: int
    sweep: int
    pin_position: np.ndarray

    @classmethod
    def from_manifest(cls, manifest: Mapping[str, Any]) -> "ProbeGrid":
        """From a probe dataset's manifest (``manifest["probe"]``)."""
        p = manifest.get("probe")
        if not isinstance(p, Mapping):
            raise MetricInputError("manifest: not a probe dataset (no 'probe' entry)")
        return cls(np.asarray(p["centres"], dtype=np.float64).reshape(-1, 2),
                   np.asarray(p["cells"], dtype=np.int64).reshape(-1, 2),
                   tuple(int(v) for v in p["grid_shape"]), float(p["resolution"]), int(p["per_cell"]),
                   int(p["pinned"]), int(p["sweep"]), np.asarray(p["pin_position"], dtype=np.float64))

    @property
    def n_cells(self) -> int:
        return len(self.centres)

    def cell_of_rows(self, n_rows: int) -> np.ndarray:
        """``(n_rows,)`` cell index of every transition (one-step episodes, in episode order)."""
        if n_rows != self.n_cells * self.per_cell:
            raise MetricInputError(f"n_rows: expected {self.n_cells} cells x {self.per_cell} = "
                                   f"{self.n_cells * self.per_cell} transitions, got {n_rows}")
        return np.repeat(np.arange(self.n_cells), self.per_cell)


def dynamic_dims(schema: Any) -> list[int]:
    """Columns of the dynamic (position and velocity) variables of a state schema."""
    return sorted(i for t in DYNAMIC_TAGS for i in schema.indices(tag=t))


def agent_dims(schema: Any, agent: int, tags: Sequence[str] = ("position",)) -> list[int]:
    """Columns of ``agent``'s variables with the given tags (default: its position)."""
    return sorted(i for t in tags for i in schema.indices(tag=t, agent=agent))


def cell_errors(pred: np.ndarray, target: np.ndarray, sigma: np.ndarray, dims: Sequence[int],
                cell_of_row: np.ndarray, n_cells: int, missing: float | None = None,
                states: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-transition err ``(n,)`` of Eq. (err-dyn) on ``dims`` and its per-cell mean ``(n_cells,)``.

    Args:
        pred, target: ``(n, d)`` predicted and true s_{t+1}.
        sigma: ``(d,)`` marginal std per dimension (the training targets').
        dims: the dimensions averaged over.
        cell_of_row: ``(n,)`` cell of every row, values in ``[0, n_cells)``.
        missing, states: hidden entries left out (:func:`normalized_error`); a row with none of
            ``dims`` observed counts in no cell.
    """
    err = normalized_error(pred, target, sigma, dims, missing=missing, states=states)
    cells = np.asarray(cell_of_row, dtype=np.int64)
    if cells.shape != err.shape or (cells.size and (cells.min() < 0 or cells.max() >= n_cells)):
        raise MetricInputError(f"cell_of_row: expected ({len(err)},) indices in [0, {n_cells})")
    seen = np.isfinite(err)
    counts = np.bincount(cells[seen], minlength=n_cells)
    sums = np.bincount(cells[seen], weights=err[seen], minlength=n_cells)
    with np.errstate(invalid="ignore", divide="ignore"):
        return err, np.where(counts > 0, sums / np.maximum(counts, 1), np.nan)


# ---- the a-priori interaction zone --------------------------------------------------------------
def give_way_regions(layout: Layout, centres: np.ndarray) -> np.ndarray:
    """``(k,)`` labels ``"notch"``, ``"connector"`` or ``"wall"`` of give_way cells
    (:func:`icwm_mj.envs.give_way.bay_regions`)."""
    from icwm_mj.envs.give_way import bay_regions

    try:
        return bay_regions(layout, centres)
    except ValueError as e:
        raise MetricInputError(str(e)) from e


def interaction_zone(layout: Layout, centres: np.ndarray, pin_position: np.ndarray | None = None) -> np.ndarray:
    """``(k,)`` bool: which cells lie in the env's a-priori interaction zone, as the env defines it
    (``Sim.interaction_zone``): give_way the bay, navigation the pinned agent's lidar disc, two_door
    the cells by a door closed at the start."""
    from icwm_mj.settings import check_args

    try:
        return check_args(layout.env).sim_class().interaction_zone(layout, centres, pin_position)
    except ValueError as e:
        raise MetricInputError(str(e)) from e


@dataclass(frozen=True)
class ZoneStatistics:
    """In/out zone comparison of per-cell errors.

    Attributes:
        ratio: r_z = mean(in-zone cells) / mean(all out-of-zone cells).
        matched_ratio: mean(in) / mean(the size-matched out-of-zone pool).
        p_value: one-sided Mann-Whitney p (in-zone cells > the size-matched pool).
        n_in, n_out: zone cells and out-of-zone cells.
    """

    ratio: float
    matched_ratio: float
    p_value: float
    n_in: int
    n_out: int


def zone_statistics(cell_err: np.ndarray, zone: np.ndarray, seed: int = 0) -> ZoneStatistics:
    """r_z of the per-cell errors with its test against a seeded size-matched pool outside the zone."""
    e = np.asarray(cell_err, dtype=np.float64)
    z = np.asarray(zone, dtype=bool)
    if e.shape != z.shape:
        raise MetricInputError(f"zone: shape {z.shape} does not match cell_err {e.shape}")
    ok = np.isfinite(e)
    inside, outside = e[z & ok], e[~z & ok]
    if inside.size == 0 or outside.size == 0:
        raise MetricInputError(f"zone: need cells inside ({inside.size}) and outside ({outside.size}) the zone")
    rng = np.random.default_rng(seed)
    pool = outside if outside.size <= inside.size else rng.choice(outside, inside.size, replace=False)
    test = zone_ratio_test(inside, pool)
    full = float(inside.mean() / outside.mean()) if outside.mean() > 0 else float("inf")
    return ZoneStatistics(full, test.ratio, test.p_value, int(inside.size), int(outside.size))


def flag_cells(pred: np.ndarray, target: np.ndarray, sigma: np.ndarray, dims: Sequence[int],
               cell_of_row: np.ndarray, n_cells: int, q: float = 0.05, n_permutations: int = 500,
               seed: int = 0, missing: float | None = None,
               states: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Per-cell MMD permutation test of predicted vs true s_{t+1} on ``dims`` (each divided by
    ``sigma``), BH-FDR at level ``q`` over the cells. With ``missing``, only the rows with every
    one of ``dims`` observed (:func:`observed`) are compared.

    Returns (p-values ``(n_cells,)``, flagged ``(n_cells,)`` bool); cells with fewer than two
    transitions get p = 1.
    """
    p = np.asarray(pred, dtype=np.float64)
    t = np.asarray(target, dtype=np.float64)
    idx = np.asarray(list(dims), dtype=np.int64)
    scale = np.asarray(sigma, dtype=np.float64)[idx] + 1e-6
    zp, zt = p[:, idx] / scale, t[:, idx] / scale
    cells = np.asarray(cell_of_row, dtype=np.int64)
    if missing is not None:   # rows with a hidden entry go to no cell (index n_cells)
        cells = np.where(observed(p, t, missing, states)[:, idx].all(axis=1), cells, n_cells)
    order = np.argsort(cells, kind="stable")
    bounds = np.searchsorted(cells[order], np.arange(n_cells + 1))
    pvals = np.ones(n_cells)
    for k in range(n_cells):
        rows = order[bounds[k]:bounds[k + 1]]
        if rows.size < 2:
            continue
        a, b = zp[rows], zt[rows]
        if np.allclose(a, b, rtol=0.0, atol=1e-12):
            continue
        pvals[k] = mmd_permutation_test(a, b, n_permutations=n_permutations, seed=seed + k).p_value
    reject, _ = benjamini_hochberg(pvals, q)
    return pvals, reject


# ---- one probe, one model -----------------------------------------------------------------------
@dataclass(frozen=True)
class ErrorMap:
    """Per-cell errors of one model on one probe dataset.

    Attributes:
        grid: the probe's cells.
        err: ``(k,)`` per-cell err on the dynamic dims.
        err_pos: ``(k,)`` per-cell err on the swept agent's position dims.
        err_vel: ``(k,)`` per-cell err on the velocity dims (every agent's).
        zone: ``(k,)`` interaction-zone cells.
        p_values, flagged: ``(k,)`` MMD p-values and BH flags (None when not computed).
    """

    grid: ProbeGrid
    err: np.ndarray
    err_pos: np.ndarray
    err_vel: np.ndarray
    zone: np.ndarray
    p_values: np.ndarray | None = None
    flagged: np.ndarray | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def mean_err(self) -> float:
        return float(np.nanmean(self.err))

    @property
    def mean_err_pos(self) -> float:
        return float(np.nanmean(self.err_pos))


def error_map(pred: np.ndarray, target: np.ndarray, sigma: np.ndarray, schema: Any, grid: ProbeGrid,
              layout: Layout, *, flag: bool = True, q: float = 0.05, n_permutations: int = 500,
              seed: int = 0, missing: float | None = None, states: np.ndarray | None = None) -> ErrorMap:
    """The :class:`ErrorMap` of predictions ``pred (n, d)`` on a probe with true s_{t+1} ``target``
    (with ``missing`` and the probe's ``states``: over the observed entries only)."""
    cell_of = grid.cell_of_rows(len(target))
    dyn = dynamic_dims(schema)
    hide = {"missing": missing, "states": states}
    _, err = cell_errors(pred, target, sigma, dyn, cell_of, grid.n_cells, **hide)
    _, err_pos = cell_errors(pred, target, sigma, agent_dims(schema, grid.sweep), cell_of, grid.n_cells, **hide)
    vel = sorted(schema.indices(tag="velocity"))
    _, err_vel = cell_errors(pred, target, sigma, vel, cell_of, grid.n_cells, **hide) if vel else (None, err * np.nan)
    zone = interaction_zone(layout, grid.centres, grid.pin_position)
    pv = fl = None
    if flag:
        pv, fl = flag_cells(pred, target, sigma, dyn, cell_of, grid.n_cells, q, n_permutations, seed, **hide)
    return ErrorMap(grid, err, err_pos, err_vel, zone, pv, fl)


def summarize_maps(maps: Sequence[ErrorMap], seed: int = 0) -> dict[str, float]:
    """Average over the pinned-agent datasets: global err (``e``), err_pos, r_z and its p, flagged
    share, as the paper's table does ("both datasets averaged"); p is the largest of the datasets'."""
    if not maps:
        raise MetricInputError("maps: need at least one ErrorMap")
    zs = []
    for m in maps:
        try:
            zs.append(zone_statistics(m.err, m.zone, seed))
        except MetricInputError:
            zs.append(None)
    good = [z for z in zs if z is not None]
    out = {
        "err": float(np.mean([m.mean_err for m in maps])),
        "err_pos": float(np.mean([m.mean_err_pos for m in maps])),
        "r_z": float(np.mean([z.ratio for z in good])) if good else float("nan"),
        "r_z_matched": float(np.mean([z.matched_ratio for z in good])) if good else float("nan"),
        "p_zone": float(max(z.p_value for z in good)) if good else float("nan"),
        "n_cells": float(np.mean([m.grid.n_cells for m in maps])),
        "n_zone": float(np.mean([m.zone.sum() for m in maps])),
    }
    if all(m.flagged is not None for m in maps):
        out["flagged_share"] = float(np.mean([m.flagged.mean() for m in maps]))
        zf = [m.flagged[m.zone].mean() for m in maps if m.zone.any()]
        out["flagged_share_zone"] = float(np.mean(zf)) if zf else float("nan")
    return out


def merged_cells(maps: Sequence[ErrorMap], values: str = "err") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Union of the datasets' cells, for drawing: centres ``(m, 2)``, the mean of ``values`` over the
    datasets holding each cell ``(m,)`` and whether any dataset flagged it ``(m,)``."""
    keyed: dict[tuple[float, float], list] = {}
    for mp in maps:
        vals = getattr(mp, values)
        flags = mp.flagged if mp.flagged is not None else np.zeros(mp.grid.n_cells, bool)
        for c, v, f in zip(mp.grid.centres, vals, flags):
            key = (round(float(c[0]), 6), round(float(c[1]), 6))
            keyed.setdefault(key, [[], False])
            keyed[key][0].append(v)
            keyed[key][1] |= bool(f)
    cents = np.array(list(keyed), dtype=np.float64).reshape(-1, 2)
    vals = np.array([np.nanmean(v[0]) if np.isfinite(v[0]).any() else np.nan for v in keyed.values()])
    flagged = np.array([v[1] for v in keyed.values()], dtype=bool)
    return cents, vals, flagged


# ---- the maps file of an analysis' error-map cell -----------------------------------------------
MAPS_FILE = "maps.npz"
"""File name of the maps in an error-map cell's folder (written by :func:`save_maps`)."""


def save_maps(path: Path, sigma: np.ndarray, maps: Mapping[str, Sequence[ErrorMap]]) -> None:
    """Write ``{"model" | "persistence" | "linear": [ErrorMap per pinned dataset]}`` and the training
    targets' std ``sigma (d,)`` to ``path`` (npz, atomically); the maps of dataset ``k`` share one grid."""
    from icwm_mj.io import atomic_write_bytes

    arrays: dict[str, np.ndarray] = {"sigma": sigma}
    n = len(next(iter(maps.values()))) if maps else 0
    for k in range(n):
        grid = next(iter(maps.values()))[k].grid
        arrays[f"pin/{k}"] = grid.pin_position
        arrays[f"meta/{k}"] = np.array([grid.resolution, grid.per_cell, grid.pinned, grid.sweep,
                                        *grid.grid_shape], dtype=np.float64)
        for who, per in maps.items():
            em = per[k]
            arrays[f"{who}/{k}/centres"] = em.grid.centres
            arrays[f"{who}/{k}/cells"] = em.grid.cells
            for fld in ("err", "err_pos", "err_vel", "zone"):
                arrays[f"{who}/{k}/{fld}"] = np.asarray(getattr(em, fld))
            if em.p_values is not None:
                arrays[f"{who}/{k}/p_values"] = em.p_values
                arrays[f"{who}/{k}/flagged"] = em.flagged
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    atomic_write_bytes(Path(path), buf.getvalue())


def load_maps(folder: Path) -> dict[str, list[ErrorMap]]:
    """``{"model" | "persistence" | "linear": [ErrorMap per pinned dataset]}`` of a map cell's folder
    (its :data:`MAPS_FILE`, written by :func:`save_maps`)."""
    z = np.load(Path(folder) / MAPS_FILE, allow_pickle=False)
    out: dict[str, list[ErrorMap]] = {}
    k = 0
    while f"pin/{k}" in z:
        res, per, pinned, sweep, ny, nx = z[f"meta/{k}"]
        for who in ("model", "persistence", "linear"):
            grid = ProbeGrid(z[f"{who}/{k}/centres"], z[f"{who}/{k}/cells"], (int(ny), int(nx)), float(res),
                             int(per), int(pinned), int(sweep), z[f"pin/{k}"])
            pv = z[f"{who}/{k}/p_values"] if f"{who}/{k}/p_values" in z else None
            fl = z[f"{who}/{k}/flagged"].astype(bool) if f"{who}/{k}/flagged" in z else None
            out.setdefault(who, []).append(ErrorMap(grid, z[f"{who}/{k}/err"], z[f"{who}/{k}/err_pos"],
                                                    z[f"{who}/{k}/err_vel"], z[f"{who}/{k}/zone"].astype(bool),
                                                    pv, fl))
        k += 1
    return out


__all__ = ["DYNAMIC_TAGS", "MAPS_FILE", "ErrorMap", "ProbeGrid", "ZoneStatistics", "agent_dims", "cell_errors",
           "dynamic_dims", "error_map", "flag_cells", "give_way_regions", "interaction_zone", "load_maps",
           "merged_cells", "save_maps", "summarize_maps", "zone_statistics"]
