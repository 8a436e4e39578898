"""Layout shift: ratios, the cell correspondence and Δ surface, novel cells, the velocity split."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.evaluation.error_density import ErrorMap, ProbeGrid, give_way_regions
from icwm_mj.evaluation.layout_shift import (
    delta_surface,
    generalization_ratios,
    match_cells,
    novel_cell_summary,
    region_medians,
    to_source_map,
    training_speed_by_region,
    velocity_split,
)
from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.shifts import SHIFTS


def _cells(layout, res=0.04):
    xs, ys, reach = layout.reachable_grid(res)
    iy, ix = np.nonzero(reach)
    return np.c_[xs[ix], ys[iy]], np.c_[iy, ix], reach.shape


def _map(layout, err, res=0.04):
    c, cells, shape = _cells(layout, res)
    grid = ProbeGrid(c, cells, shape, res, 1, 1, 0, np.zeros(2))
    e = np.asarray(err(c), dtype=float)
    return ErrorMap(grid, e, 2 * e, 3 * e, give_way_regions(layout, c) == "notch")


def test_mirror_cells_map_one_to_one_and_easy_opens_novel_cells():
    src = default_layout("give_way")
    mir, easy = SHIFTS["give_way"]["mirror"](src), SHIFTS["give_way"]["easy"](src)
    cs, _, _ = _cells(src)
    cm, _, _ = _cells(mir)
    # the reflected grid is offset by half a cell (0.98 m is not a whole number of cells): nearest within half a cell
    idx = match_cells(cs, cm, to_source_map("give_way", "mirror", src), tol=0.02 + 1e-9)
    assert np.mean(idx >= 0) > 0.9 and len(np.unique(idx[idx >= 0])) == (idx >= 0).sum()
    assert np.all(idx[give_way_regions(mir, cm) == "wall"] >= 0)     # the corridor is all shared
    ce, _, _ = _cells(easy)
    idx = match_cells(cs, ce, to_source_map("give_way", "easy", src), tol=0.01)
    novel = idx < 0
    assert novel.sum() > 0 and np.all(give_way_regions(easy, ce[novel]) == "notch")
    # the shared cells are exactly the source cells found again
    assert len(np.unique(idx[~novel])) == (~novel).sum()


def test_ratios_delta_and_novel_summary():
    src, easy = default_layout("give_way"), SHIFTS["give_way"]["easy"](default_layout("give_way"))
    a = _map(src, lambda c: np.ones(len(c)))
    cs, _, _ = _cells(src)
    novel_of = lambda c: match_cells(cs, c, to_source_map("give_way", "easy", src), 0.02 + 1e-9) < 0  # noqa: E731
    b = _map(easy, lambda c: np.where(novel_of(c), 10.0, np.where(c[:, 0] > 0, 2.0, 1.0)))
    r = generalization_ratios([a], [b])
    assert r.rho_dyn == pytest.approx(b.mean_err / a.mean_err) and r.rho_pos == pytest.approx(r.rho_dyn)
    surf = delta_surface(a, b, to_source_map("give_way", "easy", src))
    assert np.all(np.isnan(surf.delta[surf.novel])) and surf.novel.sum() > 0
    assert set(np.unique(surf.delta[~surf.novel])) == {0.0, 1.0}
    s = novel_cell_summary(surf)
    assert s.n_novel == surf.novel.sum() and s.n_shared == len(cs)
    assert s.ratio == pytest.approx(10.0 / s.median_shared) and s.share_above_5x == 1.0


def test_region_medians_and_velocity_split_sign():
    regions = np.array(["wall"] * 4 + ["connector"] * 2 + ["notch"] * 2)
    ricwm = np.array([1.0, 1, 1, 1, 0.1, 0.1, 0.01, 0.01])
    icwm = np.ones(8)
    d = velocity_split(ricwm, icwm, regions)
    assert d["wall"] == pytest.approx(0.0) and d["connector"] == pytest.approx(-1.0)
    assert d["notch"] == pytest.approx(-2.0)
    assert region_medians(icwm, regions)["notch"] == 1.0


def test_training_speed_by_region():
    lay = default_layout("give_way")
    from icwm_mj.envs.registry import make
    sim = make("give_way", batch=1, seed=0)
    names = sim.schema.names
    s = np.zeros((3, len(names)))
    rows = {"wall": (-2.0, 0.0, 1.0), "connector": (0.0, 0.0, 0.5), "notch": (0.0, 0.3, 0.1)}
    for k, (x, y, v) in enumerate(rows.values()):
        s[k, names.index("agent0.x")], s[k, names.index("agent0.y")], s[k, names.index("agent0.vx")] = x, y, v
        s[k, names.index("agent1.x")] = -2.0 + 0.1 * k           # agent 1 in the wall region, at rest
    sp = training_speed_by_region(s, sim.schema, lay)
    assert sp["connector"] == 0.5 and sp["notch"] == pytest.approx(0.1)
    assert sp["wall"] == pytest.approx(0.0)                      # median of 1.0, 0, 0, 0
