"""viser replays: the scene read from the MuJoCo model, recordings and HTML carrying the dataset's
positions, the side panel's values, the live server on loopback."""

from __future__ import annotations

import urllib.request

import numpy as np
import pytest

from icwm_mj.collect.datasets import CollectSpec, collect_to
from icwm_mj.envs.registry import make, sim_class
from icwm_mj.experts import load_expert
from icwm_mj.scenes.builder import build_model
from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.shifts import apply_shifts
from icwm_mj.viz.replay import (
    ReplayServer,
    ViewError,
    attach_model,
    decode_recording,
    embedded_recording,
    load_source,
    panel_values,
    read_recording,
    record_replay,
    recorded_positions,
)
from icwm_mj.viz.scene3d import lidar_segments, scene_geometry

FPS = 10.0


@pytest.fixture(scope="module")
def two_door(scripted_episodes):
    return scripted_episodes("two_door", episodes=2, max_steps=25, batch=2)


@pytest.fixture(scope="module")
def two_door_model(two_door, tmp_path_factory):
    import torch

    from icwm_mj.collect.storage import load_dataset
    from icwm_mj.models import AWM, ModelConfig, TrainConfig

    torch.set_num_threads(1)
    tr = load_dataset(two_door).transitions()
    model = AWM(ModelConfig(n_agents=2), TrainConfig(epochs=2, progress=False, device="cpu")).fit(tr, tr)
    return model.save(tmp_path_factory.mktemp("model") / "awm")


@pytest.mark.parametrize("env,shift", [("navigation", None), ("give_way", "mirror"), ("two_door", "rotated")])
def test_scene_geometry_is_read_from_the_model(env, shift):
    layout = default_layout(env)
    if shift:
        layout = apply_shifts(layout, [shift])
    geom = scene_geometry(build_model(layout, sim_class(env).physics())[0])
    assert len(geom.walls) == len(layout.walls)
    walls = sorted((round(w.center[0], 6), round(w.center[1], 6)) for w in geom.walls)
    assert walls == sorted((round(w.center[0], 6), round(w.center[1], 6)) for w in layout.walls)
    assert sorted(d.color_name for d in geom.doors) == sorted(d.color for d in layout.doors)
    for d, ld in zip(sorted(geom.doors, key=lambda d: d.name), sorted(layout.doors, key=lambda d: d.name)):
        assert np.allclose(d.box.center[:2], ld.center) and d.length == pytest.approx(2 * ld.half[ld.open_axis == "y"])
    assert [a.index for a in geom.agents] == list(range(layout.n_agents))
    assert all(a.radius == pytest.approx(layout.agent_radius) for a in geom.agents)
    assert all(a.heading == (env == "two_door") for a in geom.agents)
    assert all(len(a.rays) == (12 if env == "navigation" else 0) for a in geom.agents)


def test_lidar_segments_end_where_the_state_says():
    sim = make("navigation", seed=0)
    sim.place(0, position=[0.0, 0.0], velocity=[0, 0])
    sim.place(1, position=[0.3, 0.0], velocity=[0, 0])
    state = dict(zip(sim.schema.names, sim.true_state()[0]))
    geom = scene_geometry(build_model(sim.layout, sim_class("navigation").physics())[0])
    seg = lidar_segments(state, geom.agents[0])
    lengths = np.linalg.norm(seg[:, 1, :2] - seg[:, 0, :2], axis=1)
    assert np.allclose(lengths, [state[f"agent0.lidar{k:02d}"] for k in range(12)])
    assert lengths[0] == pytest.approx(0.2, abs=1e-6)          # ray 0 points at agent 1 (0.3 - r)
    assert np.allclose(seg[0, 1, :2], [0.2, 0.0], atol=1e-6)


def _position_at(positions, t):
    """The last position a recording set at or before time t (unchanged positions are not resent)."""
    return [p for tt, p in positions if tt <= t + 1e-9][-1]


def test_recording_and_html_carry_the_scene_and_the_dataset_positions(two_door, tmp_path):
    source = load_source(two_door)
    ep = source.episode(1)
    out = record_replay(source, viser_out=tmp_path / "r.viser", html_out=tmp_path / "r.html", episode=1, fps=FPS)
    for rec in (read_recording(out["viser"]), decode_recording(embedded_recording(out["html"].read_text()))):
        msgs = [m for _, m in rec["messages"]]
        captions = [m for m in msgs if m.get("name") == "/caption"
                    and m["type"] in ("LabelMessage", "SceneNodeUpdateMessage")]
        assert len(captions) == ep.steps + 1                       # one frame per step
        assert rec["durationSeconds"] == pytest.approx((ep.steps + 1) / FPS)
        boxes = {m["name"] for m in msgs if m["type"] == "BoxMessage"}
        assert {f"/truth/walls/{k:02d}" for k in range(len(source.layout.walls))} <= boxes
        assert {"/truth/doors/red", "/truth/doors/blue"} <= boxes
        names = source.state_names
        for i in range(2):
            pos = recorded_positions(rec, f"/truth/agents/{i}")
            for t in range(ep.steps + 1):
                x, y, _ = _position_at(pos, t / FPS)
                assert (x, y) == (ep.states[t, names.index(f"agent{i}.x")], ep.states[t, names.index(f"agent{i}.y")])
    html = out["html"].read_text()
    assert "<script src=\"http" not in html and "window.__VISER_EMBED_DATA__" in html


def test_panel_values_equal_the_dataset_and_the_model(two_door, two_door_model):
    from icwm_mj.collect.storage import load_dataset
    from icwm_mj.models import load_model

    ds = load_dataset(two_door)
    source = attach_model(load_source(two_door), two_door_model)
    model = load_model(two_door_model, device="cpu")
    a = int(ds.offsets[1])
    for t in (0, 1, 7, int(ds.lengths[1])):
        v = panel_values(source, 1, t)
        assert list(v["state"].values()) == ds.states[a + t].tolist()
        assert list(v["state"]) == list(ds.schema.names)
        if t < ds.lengths[1]:
            assert list(v["action"].values()) == ds.actions[a + t].tolist()
        else:
            assert v["action"] == {}
        if t == 0:
            assert v["prediction"] is None and v["error"] is None
        else:
            want = model.predict(ds.states[a + t - 1][None], ds.actions[a + t - 1][None])[0]
            assert np.allclose(list(v["prediction"].values()), want, atol=1e-6)
            z = (want - ds.states[a + t]) / (model.target_std + 1e-6)
            assert v["error"]["mse_std"] == pytest.approx(float(np.mean(z ** 2)), rel=1e-5)


def test_live_server_panel_follows_the_timeline_and_shuts_down(two_door, two_door_model):
    from icwm_mj.collect.storage import load_dataset

    ds = load_dataset(two_door)
    source = attach_model(load_source(two_door), two_door_model)
    server = ReplayServer(source, port=0)
    try:
        assert server.url == f"http://127.0.0.1:{server.port}"
        with urllib.request.urlopen(server.url, timeout=5) as r:
            assert r.status == 200
        server.episode.value = 1
        server.timeline.value = 5
        assert server.shown == (1, 5)
        assert list(server.values["state"].values()) == ds.states[int(ds.offsets[1]) + 5].tolist()
        x = ds.states[int(ds.offsets[1]) + 5, ds.schema.index("agent0.x")]
        assert f"| agent0.x | {x:+.4f} |" in server.panel.content
        assert np.allclose(server.truth.agents[0].position[:2], ds.states[int(ds.offsets[1]) + 5, :2])
        assert server.pred.agents[0].visible
    finally:
        server.close()
    with pytest.raises(OSError):
        urllib.request.urlopen(server.url, timeout=2)


def test_a_bad_source_is_a_clear_error(tmp_path, two_door):
    with pytest.raises(ViewError, match="no such file"):
        load_source(tmp_path / "missing.arrow")
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ViewError, match="unknown file kind"):
        load_source(tmp_path / "notes.txt")
    bad = tmp_path / "bad.arrow"
    bad.write_bytes(two_door.read_bytes()[:-10])
    (tmp_path / "bad.json").write_text(two_door.with_suffix(".json").read_text())
    with pytest.raises(ViewError, match="bytes"):
        load_source(bad)
    (tmp_path / "bad.viser").write_bytes(b"not a recording at all")
    with pytest.raises(ViewError, match="recording"):
        load_source(tmp_path / "bad.viser")


def test_a_recording_is_served_with_the_viser_client_on_loopback(two_door, tmp_path):
    from icwm_mj.viz.replay import RecordingServer

    rec = record_replay(load_source(two_door), viser_out=tmp_path / "r.viser", max_steps=3)["viser"]
    server = RecordingServer(rec, port=0)
    try:
        assert server.url.startswith(f"http://127.0.0.1:{server.port}/?playbackPath=")
        with urllib.request.urlopen(f"http://127.0.0.1:{server.port}/recording.viser", timeout=5) as r:
            assert r.read() == rec.read_bytes()
        with urllib.request.urlopen(server.url, timeout=5) as r:
            assert b"<html" in r.read(2000).lower()
    finally:
        server.close()
    assert len(read_recording(rec)["messages"]) > 0


def test_a_masked_agent_is_hidden_in_the_replay(tmp_path):
    from icwm_mj.envs.schema import MISSING

    path = tmp_path / "partial.arrow"
    spec = CollectSpec("two_door", kind="biased_optimal", obs="partial", episodes=1, max_steps=40, batch=1)
    ds = collect_to(path, spec, load_expert("two_door", kind="scripted"), progress=False)
    masked = ds.states[:, ds.schema.index("agent1.x")] == MISSING
    assert masked.any() and not masked.all()
    rec = read_recording(record_replay(load_source(path), viser_out=tmp_path / "p.viser", fps=FPS)["viser"])
    vis = [(t, m["visible"]) for t, m in rec["messages"] if m["type"] == "SetSceneNodeVisibilityMessage"
           and m["name"] == "/truth/agents/1/body"]
    for t in range(len(masked)):
        assert [v for tt, v in vis if tt <= t / FPS + 1e-9][-1] == (not masked[t])
