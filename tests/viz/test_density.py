"""Error-density replays: per-cell errors from grid probes and a model, BH-flagged cells, the
recording with σ as the timeline."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from icwm_mj.collect.probes import collect_probes
from icwm_mj.collect.storage import load_dataset
from icwm_mj.evaluation import normalized_error
from icwm_mj.viz.density import (build_maps, cell_p_values, interaction_zone, load_density_inputs,
                                 probe_errors, record_density)
from icwm_mj.viz.replay import ViewError, decode_recording, embedded_recording, read_recording


@pytest.fixture(scope="module")
def give_way(tmp_path_factory):
    """Both give_way probe datasets (coarse grid) and two small models labelled as two σ."""
    import torch

    from icwm_mj.models import AWM, ModelConfig, TrainConfig

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("density")
    paths = collect_probes("give_way", root / "probes", per_cell=4, coarsen=4.0, progress=False)
    tr = load_dataset(paths[0]).transitions()
    dirs = []
    for k, epochs in enumerate((1, 3)):
        model = AWM(ModelConfig(n_agents=2), TrainConfig(epochs=epochs, seed=k, progress=False, device="cpu"))
        dirs.append(model.fit(tr, tr).save(root / f"awm{k}"))
    return paths, dirs


def test_cell_errors_are_the_mean_normalized_dynamic_error_of_each_cell(give_way):
    paths, dirs = give_way
    layout, probes, models = load_density_inputs(paths, [f"0.01={dirs[0]}", f"0.5={dirs[1]}"])
    assert [label for label, _ in models] == ["σ = 0.01 (awm)", "σ = 0.5 (awm)"]
    maps = build_maps(layout, probes, models)
    model = models[0][1]
    per_probe = []
    for ds in probes:
        tr = ds.transitions()
        dims = [k for k, v in enumerate(ds.schema.vars) if v.tag in ("position", "velocity")]
        err = normalized_error(model.predict_dataset(tr), tr.next_states, model.target_std, dims)
        got, cells = probe_errors(model, ds)
        assert np.array_equal(got, err)
        p = ds.manifest["probe"]
        want = {}
        for e, cell in enumerate(p["cells"]):                 # per_cell one-step episodes per cell
            want[tuple(cell)] = err[e * p["per_cell"]:(e + 1) * p["per_cell"]].mean()
        per_probe.append(want)
    m = maps[0]
    for cell in set(per_probe[0]) | set(per_probe[1]):
        vals = [w[cell] for w in per_probe if cell in w]
        assert m.err[cell] == pytest.approx(np.mean(vals))
    assert np.isnan(m.err).sum() == m.err.size - len(set(per_probe[0]) | set(per_probe[1]))
    assert m.mean_err == pytest.approx(np.nanmean(m.err))
    zone = interaction_zone(layout, probes[0].manifest["probe"])
    assert zone.kind == "rect" and zone.contains(np.array([[0.0, 0.4]]))[0] and not zone.contains(np.array([[1.0, 0.0]]))[0]


def test_cell_p_values_match_scipy_mann_whitney():
    rng = np.random.default_rng(0)
    cell = np.repeat(np.arange(6), 20)
    err = rng.exponential(size=cell.size) + (cell == 3) * 1.5
    ids, p = cell_p_values(err, cell)
    for k in ids:
        ref = stats.mannwhitneyu(err[cell == k], err[cell != k], alternative="greater",
                                 method="asymptotic", use_continuity=False).pvalue
        assert p[k] == pytest.approx(ref, rel=1e-9)
    assert p[3] < 1e-6 and p.argmin() == 3


def test_density_recording_has_one_frame_per_sigma(give_way, tmp_path):
    paths, dirs = give_way
    layout, probes, models = load_density_inputs(paths, [f"0.01={dirs[0]}", f"0.5={dirs[1]}"])
    maps = build_maps(layout, probes, models)
    out = record_density(layout, probes, maps, viser_out=tmp_path / "d.viser", html_out=tmp_path / "d.html",
                         seconds_per_frame=2.0)
    for rec in (read_recording(out["viser"]), decode_recording(embedded_recording(out["html"].read_text()))):
        assert rec["durationSeconds"] == pytest.approx(4.0)
        msgs = rec["messages"]
        images = {m["name"] for _, m in msgs if m["type"] == "ImageMessage"}
        assert images == {"/heat/0", "/heat/1"}
        captions = [m["updates"]["text"] for _, m in msgs if m["type"] == "SceneNodeUpdateMessage"
                    and m["name"] == "/caption"]
        assert "σ = 0.01" in captions[0] and "σ = 0.5" in captions[-1]
        shown = [(t, m["name"]) for t, m in msgs if m["type"] == "SetSceneNodeVisibilityMessage"
                 and m["name"].startswith("/heat/") and m["visible"]]
        assert ("/heat/1", ) == tuple({n for t, n in shown if t >= 2.0})
        assert len({m["name"] for _, m in msgs if m["type"] == "BoxMessage" and m["name"].startswith("/scene/walls/")}) \
            == len(layout.walls)
        pins = [m for _, m in msgs if m["type"] == "SetPositionMessage" and m["name"].startswith("/pins/")]
        assert sorted(tuple(p["position"][:2]) for p in pins) == sorted(
            tuple(ds.manifest["probe"]["pin_position"]) for ds in probes)


def test_density_inputs_are_checked(give_way, tmp_path):
    paths, dirs = give_way
    with pytest.raises(ViewError, match="at least one --model"):
        load_density_inputs(paths, [])
    with pytest.raises(ViewError, match="not a world-model checkpoint"):
        load_density_inputs(paths, [f"0.1={tmp_path}"])
    with pytest.raises(ViewError, match="not a probe dataset"):
        load_density_inputs([tmp_path / "nope.arrow"], [str(dirs[0])])
