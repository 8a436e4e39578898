"""Error-density replays: the analyses' per-cell maps (icwm_mj.evaluation.error_density) merged
over the pinned-agent probes, drawn with σ as the timeline."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.collect.probes import collect_probes
from icwm_mj.collect.storage import load_dataset
from icwm_mj.evaluation import error_density as ed
from icwm_mj.scenes.layout import Layout
from icwm_mj.viz.density import load_models, load_probes, maps_from_models, record_density, zone_outline
from icwm_mj.viz.replay import (
    ViewError,
    attach_model,
    decode_recording,
    embedded_recording,
    load_source,
    read_recording,
)


@pytest.fixture(scope="module")
def give_way(tmp_path_factory):
    """Both give_way probe datasets (coarse grid) and two small models labelled as two σ."""
    import torch

    from icwm_mj.models import AWM, ModelConfig, TrainConfig

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("density")
    paths = collect_probes("give_way", root / "probes", per_cell=3, coarsen=2.0, progress=False)
    tr = load_dataset(paths[0]).transitions()
    dirs = []
    for k, epochs in enumerate((1, 3)):
        model = AWM(ModelConfig(n_agents=2), TrainConfig(epochs=epochs, seed=k, progress=False, device="cpu"))
        dirs.append(model.fit(tr, tr).save(root / f"awm{k}"))
    return paths, dirs


def test_maps_are_the_analyses_error_maps_merged_over_the_probes(give_way):
    paths, dirs = give_way
    layout, probes = load_probes(paths)
    models = load_models([f"0.01={dirs[0]}", f"0.5={dirs[1]}"])
    assert [label for label, _ in models] == ["σ = 0.01 (awm)", "σ = 0.5 (awm)"]
    maps = maps_from_models(probes, models, n_permutations=20)
    model = models[0][1]
    per = []
    for k, ds in enumerate(probes):
        tr = ds.transitions()
        per.append(ed.error_map(model.predict_dataset(tr), tr.next_states, model.target_std, ds.schema,
                                ed.ProbeGrid.from_manifest(ds.manifest), layout, n_permutations=20, seed=k))
    centres, err, flagged = ed.merged_cells(per)
    m = maps[0]
    assert np.array_equal(m.centres, centres) and np.array_equal(m.err, err) and np.array_equal(m.flagged, flagged)
    want = ed.summarize_maps(per)
    assert m.summary.keys() == want.keys()
    assert all(v == want[k] or (np.isnan(v) and np.isnan(want[k])) for k, v in m.summary.items())
    assert np.isfinite(m.summary["r_z"])
    assert m.zone.any() and not m.zone.all()
    assert m.pins == tuple(tuple(ds.manifest["probe"]["pin_position"]) for ds in probes)
    # the heat image holds every cell's err at its place on the grid
    grid, flags, x0, y0 = m.grid()
    for (x, y), e in zip(m.centres, m.err):
        assert grid[round((y - y0) / m.resolution), round((x - x0) / m.resolution)] == e
    assert np.isfinite(grid).sum() == len(m.err)


def test_zone_outline_is_the_boundary_of_the_zone_cells():
    centres = np.array([[0.05, 0.05], [0.15, 0.05], [0.05, 0.15], [0.55, 0.55]])
    segs = zone_outline(centres, np.array([True, True, True, False]), 0.1)
    assert len(segs) == 8                                  # an L of three cells has 8 outer edges
    length = np.hypot(*(segs[:, 1] - segs[:, 0]).T).sum()
    assert length == pytest.approx(0.8)


def test_density_recording_has_one_frame_per_sigma(give_way, tmp_path):
    paths, dirs = give_way
    layout, probes = load_probes(paths)
    maps = maps_from_models(probes, load_models([f"0.01={dirs[0]}", f"0.5={dirs[1]}"]), flag=False)
    out = record_density(layout, maps, viser_out=tmp_path / "d.viser", html_out=tmp_path / "d.html",
                         seconds_per_frame=2.0)
    for rec in (read_recording(out["viser"]), decode_recording(embedded_recording(out["html"].read_text()))):
        assert rec["durationSeconds"] == pytest.approx(4.0)
        msgs = rec["messages"]
        assert {m["name"] for _, m in msgs if m["type"] == "ImageMessage"} == {"/heat/0", "/heat/1"}
        captions = [m["updates"]["text"] for _, m in msgs if m["type"] == "SceneNodeUpdateMessage"
                    and m["name"] == "/caption"]
        assert "σ = 0.01" in captions[0] and "σ = 0.5" in captions[-1]
        late = {m["name"] for t, m in msgs if m["type"] == "SetSceneNodeVisibilityMessage"
                and m["name"].startswith("/heat/") and m["visible"] and t >= 2.0}
        assert late == {"/heat/1"}
        walls = {m["name"] for _, m in msgs if m["type"] == "BoxMessage" and m["name"].startswith("/scene/walls/")}
        assert len(walls) == len(layout.walls)
        pins = [tuple(m["position"][:2]) for _, m in msgs if m["type"] == "SetPositionMessage"
                and m["name"].startswith("/pins/")]
        assert sorted(pins) == sorted(tuple(ds.manifest["probe"]["pin_position"]) for ds in probes)
        assert any(m["name"] == "/zone" for _, m in msgs if m["type"] == "LineSegmentsMessage")
        goals = sorted(tuple(m["position"][:2]) for _, m in msgs if m["type"] == "SetPositionMessage"
                       and m["name"].startswith("/scene/goals/"))
        assert goals == sorted(tuple(g) for g in layout.goals)            # give_way's fixed goals
        assert not any(m.get("name", "").startswith("/scene/agents") for _, m in msgs)


def test_density_inputs_are_checked(give_way, tmp_path):
    paths, dirs = give_way
    with pytest.raises(ViewError, match="at least one --model"):
        load_models([])
    with pytest.raises(ViewError, match="not a world-model checkpoint"):
        load_models([f"0.1={tmp_path}"])
    with pytest.raises(ViewError, match="not a probe dataset"):
        load_probes([tmp_path / "nope.arrow"])
    assert isinstance(load_probes(paths)[0], Layout)
    with pytest.raises(ViewError, match="no error maps"):
        record_density(load_probes(paths)[0], [], html_out=tmp_path / "x.html")


def test_density_from_the_command_line(give_way, tmp_path, capsys):
    from tools.view import main

    paths, dirs = give_way
    out = tmp_path / "d.viser"
    assert main(["--density", *map(str, paths), "--model", f"0.01={dirs[0]}", "--model", f"0.5={dirs[1]}",
                 "--permutations", "10", "--record", str(out)]) == 0
    rec = read_recording(out)
    assert {m["name"] for _, m in rec["messages"] if m["type"] == "ImageMessage"} == {"/heat/0", "/heat/1"}
    assert main(["--density", *map(str, paths), "--maps", str(tmp_path), "--record", str(out)]) == 2
    err = capsys.readouterr().err
    assert "maps.npz" in err


def test_maps_on_hidden_agents_score_observed_entries_only(tmp_path):
    """two_door partial: agent 1 is hidden (-99) in ~92% of probe rows; the map scores only the
    observed entries in units of their std, as the analyses' maps do, and a checkpoint whose std
    counted the -99 is flagged."""
    import torch

    from icwm_mj.data import observed_std
    from icwm_mj.envs.schema import MISSING
    from icwm_mj.io import read_manifest, write_manifest
    from icwm_mj.models import AWM, ModelConfig, TrainConfig

    torch.set_num_threads(1)
    paths = collect_probes("two_door", tmp_path / "probes", obs="partial", per_cell=3, progress=False)
    layout, probes = load_probes(paths)
    tr = probes[0].transitions()
    assert 0.85 < (tr.next_states == MISSING).any(axis=1).mean() < 0.97
    model = AWM(ModelConfig(n_agents=2), TrainConfig(epochs=2, seed=0, progress=False, device="cpu"))
    folder = model.fit(tr, tr).save(tmp_path / "awm")
    np.testing.assert_allclose(model.target_std, np.where(observed_std(tr.next_states, MISSING) > 1e-8,
                                                          observed_std(tr.next_states, MISSING), 1.0), rtol=1e-5)
    [m] = maps_from_models(probes, load_models([f"0.5={folder}"]), flag=False)
    per, naive = [], []
    for ds in probes:
        t = ds.transitions()
        grid, pred = ed.ProbeGrid.from_manifest(ds.manifest), model.predict_dataset(t)
        per.append(ed.error_map(pred, t.next_states, model.target_std, ds.schema, grid, layout, flag=False,
                                missing=MISSING, states=t.states))
        naive.append(ed.error_map(pred, t.next_states, model.target_std, ds.schema, grid, layout, flag=False))
    np.testing.assert_array_equal(m.err, ed.merged_cells(per)[1])
    # counting the hidden entries' -99 as values would put errors of ~1e4 in those cells
    assert np.nanmax(m.err) < 100 < np.nanmax(ed.merged_cells(naive)[1])
    content = read_manifest(folder / "manifest.json")
    del content["target_std_over"]
    write_manifest(folder / "manifest.json", content)
    with pytest.warns(UserWarning, match="hidden"):
        maps_from_models(probes, load_models([f"0.5={folder}"]), flag=False)
    with pytest.warns(UserWarning, match="hidden"):         # the replay's per-step error: the same unit
        attach_model(load_source(paths[0]), folder)
