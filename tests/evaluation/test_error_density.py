"""Error-density maps: per-cell errors, the interaction zone, the zone test and the MMD flags."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.collect.probes import ProbeSpec, collect_probe
from icwm_mj.evaluation.baselines import persistence
from icwm_mj.evaluation.error_density import (
    ProbeGrid,
    cell_errors,
    dynamic_dims,
    error_map,
    flag_cells,
    give_way_regions,
    interaction_zone,
    merged_cells,
    summarize_maps,
    zone_statistics,
)
from icwm_mj.evaluation.metrics import MetricInputError
from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.layout import Layout


def test_cell_errors_are_per_cell_means_of_eq_err_dyn():
    rng = np.random.default_rng(0)
    target = rng.normal(size=(12, 3))
    pred = target + np.repeat([[1.0, 0, 0], [0, 2.0, 0], [0, 0, 0]], 4, axis=0)
    sigma = np.array([1.0, 2.0, 1.0])
    err, cells = cell_errors(pred, target, sigma, [0, 1], np.repeat(np.arange(3), 4), 3)
    # ((1/1)^2 + 0)/2 = 0.5 ; (0 + (2/2)^2)/2 = 0.5 ; 0
    np.testing.assert_allclose(cells, [0.5, 0.5, 0.0], atol=1e-5)
    assert err.shape == (12,)
    with pytest.raises(MetricInputError):
        cell_errors(pred, target, sigma, [0], np.zeros(12, int) + 5, 3)


def test_give_way_zone_is_the_bay_and_regions_split_the_corridor():
    lay = default_layout("give_way")
    xs, ys, reach = lay.reachable_grid(0.04)
    iy, ix = np.nonzero(reach)
    c = np.c_[xs[ix], ys[iy]]
    lab = give_way_regions(lay, c)
    zone = interaction_zone(lay, c)
    assert np.array_equal(zone, lab == "notch")
    bay = lay.rooms[1]
    # the bay cells lie above the corridor's centre band, under the bay; the connector is at its mouth
    assert zone.sum() > 5 and np.all(c[zone, 1] > 0.04) and np.all(np.abs(c[zone, 0]) <= bay.half[0])
    assert np.all(np.abs(c[lab == "connector", 0]) <= bay.half[0] + lay.agent_radius)
    assert (lab == "wall").sum() > (lab == "connector").sum() > 0
    # the mirrored layout's bay lies below the corridor
    from icwm_mj.scenes.shifts import SHIFTS
    mir = SHIFTS["give_way"]["mirror"](lay)
    xs, ys, reach = mir.reachable_grid(0.04)
    iy, ix = np.nonzero(reach)
    z = interaction_zone(mir, np.c_[xs[ix], ys[iy]])
    # (the grid starts at bounds.lo and 0.98 m is not a whole number of 0.04 m cells: the mirrored
    # grid is offset by half a cell, so the bay holds a few cells fewer)
    assert abs(int(z.sum()) - int(zone.sum())) <= 4 and np.all(ys[iy][z] < -0.04)


def test_navigation_zone_is_the_lidar_disc():
    lay = default_layout("navigation")
    c = np.array([[0.0, 0.0], [0.3, 0.0], [0.5, 0.0]])
    assert interaction_zone(lay, c, pin_position=np.zeros(2)).tolist() == [True, True, False]
    with pytest.raises(MetricInputError):
        interaction_zone(lay, c)


def test_zone_statistics_detects_a_hot_zone_and_not_a_flat_map():
    rng = np.random.default_rng(1)
    err = rng.gamma(2.0, 1.0, size=200)
    zone = np.zeros(200, bool)
    zone[:20] = True
    flat = zone_statistics(err, zone)
    assert 0.5 < flat.ratio < 2.0 and flat.p_value > 0.01
    hot = err.copy()
    hot[zone] *= 10
    z = zone_statistics(hot, zone)
    assert z.ratio > 5 and z.p_value < 1e-4 and z.n_in == 20 and z.n_out == 180


def test_flag_cells_finds_the_cells_where_the_model_is_wrong():
    rng = np.random.default_rng(2)
    per, k = 30, 6
    target = rng.normal(size=(per * k, 2))
    pred = target.copy()
    pred[: 2 * per] += 1.5                     # cells 0 and 1: shifted predictions
    cells = np.repeat(np.arange(k), per)
    p, flagged = flag_cells(pred, target, np.ones(2), [0, 1], cells, k, n_permutations=200)
    assert flagged.tolist() == [True, True, False, False, False, False]
    assert np.all(p[2:] == 1.0)                # identical predictions are not tested


@pytest.fixture(scope="module")
def give_way_probe():
    return collect_probe(ProbeSpec("give_way", 1, per_cell=3, resolution=0.08, batch=64), progress=False)


def test_error_map_on_a_real_probe(give_way_probe):
    ds = give_way_probe
    grid = ProbeGrid.from_manifest(ds.manifest)
    lay = Layout.from_dict(ds.manifest["layout"])
    tr = ds.transitions()
    sigma = tr.next_states.std(axis=0)
    em = error_map(persistence(tr.states), tr.next_states, sigma, ds.schema, grid, lay, n_permutations=50)
    assert em.err.shape == (grid.n_cells,) and np.all(em.err > 0)
    assert em.zone.any() and not em.zone.all()
    # persistence on a swept agent at rest: its position error is the displacement of one step
    assert em.mean_err_pos > 0 and em.flagged is not None
    s = summarize_maps([em, em])
    assert s["err"] == pytest.approx(em.mean_err) and s["n_zone"] == em.zone.sum()
    cents, vals, fl = merged_cells([em, em])
    assert len(cents) == grid.n_cells and np.allclose(np.sort(vals), np.sort(em.err))
    assert len(dynamic_dims(ds.schema)) == 8   # positions and velocities, not rel.*
    with pytest.raises(MetricInputError):
        grid.cell_of_rows(tr.n + 1)


def test_each_env_defines_its_zone_on_its_sim_and_two_door_marks_the_closed_door():
    from icwm_mj.envs.core import Sim
    from icwm_mj.settings import SETTINGS, settings_for

    for rec in (SETTINGS.values() if isinstance(SETTINGS, dict) else SETTINGS):
        assert settings_for(rec.env).sim_class().interaction_zone.__func__ is not Sim.interaction_zone.__func__
    lay = default_layout("two_door")
    closed = [d for d in lay.doors if not d.initially_open]
    far = np.array([[lay.bounds.lo[0] + 0.05, lay.bounds.lo[1] + 0.05]])
    z = interaction_zone(lay, np.vstack([[d.center for d in closed], far]))
    assert z[:-1].all() and not z[-1]


def test_cells_average_the_observed_entries_and_skip_hidden_rows():
    """Cell 0 holds rows 0-1, cell 1 rows 2-3. Row 1 hides dim 1 in the target, row 3 hides both:
    cell 0 averages 1.0 (row 0: dims 0, 2 → (1 + 1) / 2) and 4.0 (row 1: dim 0 only), cell 1 only
    row 2's 9.0, where counting the -99 would make every mean ~ 5e3. The MMD flags compare only rows
    with every dim observed."""
    m = -99.0
    target = np.array([[0.0, 0.0], [0.0, m], [0.0, 0.0], [m, m]])
    pred = np.array([[1.0, 1.0], [2.0, 0.0], [3.0, 3.0], [0.0, 0.0]])
    cells = np.array([0, 0, 1, 1])
    err, per_cell = cell_errors(pred, target, np.ones(2), [0, 1], cells, 2, missing=m)
    assert err[:3] == pytest.approx([1.0, 4.0, 9.0], rel=1e-5) and np.isnan(err[3])
    assert per_cell == pytest.approx([2.5, 9.0], rel=1e-5)
    assert cell_errors(pred, target, np.ones(2), [0, 1], cells, 2)[1][1] > 1e3   # -99 counted
    pv, flagged = flag_cells(pred, target, np.ones(2), [0, 1], cells, 2, missing=m, n_permutations=20)
    assert pv.tolist() == [1.0, 1.0] and not flagged.any()   # one complete row per cell: no test
