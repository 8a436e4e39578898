"""Grid probes: every reachable cell, equal counts, pinned agent held on its goal."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.collect.probes import ProbeSpec, collect_probe, collect_probes, probe_resolution
from icwm_mj.collect.storage import load_dataset
from icwm_mj.scenes.defaults import default_layout


def _xy(ds, agent):
    names = ds.schema.names
    return ds.states[:, [names.index(f"agent{agent}.x"), names.index(f"agent{agent}.y")]]


@pytest.mark.parametrize("env,pinned,res", [("navigation", 0, 0.2), ("navigation", 1, 0.2),
                                            ("give_way", 1, 0.08), ("two_door", 0, None)])
def test_probe_covers_every_reachable_cell_equally(env, pinned, res):
    per_cell = 3
    ds = collect_probe(ProbeSpec(env, pinned, per_cell=per_cell, resolution=res, batch=64), progress=False)
    p = ds.manifest["probe"]
    sweep = p["sweep"]
    assert sweep == 1 - pinned
    lay = default_layout(env)
    r = p["resolution"]
    assert r == (res if res is not None else 0.3)            # two_door: its 13 x 6 grid of 0.3 m cells
    # every reachable cell is probed, except the ones an agent or a closed door occupies
    xs, ys, reach = lay.reachable_grid(r, sources=tuple(type(s)(lo=(s.lo[0] - r / 2, s.lo[1] - r / 2),
                                                                 hi=(s.hi[0] + r / 2, s.hi[1] + r / 2))
                                                         for s in lay.spawn))
    assert len(p["cells"]) + p["left_out_cells"] == int(reach.sum())
    iy, ix = np.nonzero(reach)
    near_pin = np.hypot(xs[ix] - p["pin_position"][0], ys[iy] - p["pin_position"][1]) < 2 * lay.agent_radius
    assert p["left_out_cells"] == int(near_pin.sum()) + (2 if env == "two_door" else 0)   # + both door cells
    starts = _xy(ds, sweep)[ds.offsets[:-1]]
    cells, counts = np.unique(np.round(starts / r - 0.5).astype(int), axis=0, return_counts=True)
    assert len(cells) == len(p["cells"]) and np.all(counts == per_cell)
    assert ds.lengths.tolist() == [1] * (per_cell * len(p["cells"]))
    # starts are at rest at the cell centres; the pinned agent stays on its target through the step
    assert np.allclose(starts, np.repeat(np.array(p["centres"]), per_cell, axis=0))
    vel = ds.states[ds.offsets[:-1]][:, [ds.schema.index(f"agent{sweep}.vx"), ds.schema.index(f"agent{sweep}.vy")]]
    assert np.all(vel == 0.0)
    assert np.allclose(_xy(ds, pinned), p["pin_position"])
    acts = ds.actions[ds._action_rows()].reshape(len(starts), 2, -1)
    assert np.all(acts[:, pinned] == 0.0) and acts[:, sweep].std() > 0.4
    # the swept agent moved: the probe records real transitions
    assert np.abs(_xy(ds, sweep)[ds.offsets[1:] - 1] - starts).max() > 1e-3


def test_probe_resolution_defaults_and_pair_of_files(tmp_path):
    assert probe_resolution(default_layout("navigation")) == 0.1
    assert probe_resolution(default_layout("two_door")) == pytest.approx(0.3)
    paths = collect_probes("give_way", tmp_path, per_cell=2, coarsen=2.0, progress=False)
    assert [p.name for p in paths] == ["probe-pin0.arrow", "probe-pin1.arrow"]
    a, b = (load_dataset(p) for p in paths)
    assert a.n_transitions == b.n_transitions > 0
    assert a.manifest["probe"]["pin_position"] == [2.29, 0.0] and b.manifest["probe"]["pin_position"] == [-2.29, 0.0]
    with pytest.raises(ValueError, match="two different agents"):
        ProbeSpec("navigation", pinned=0, sweep=0)
