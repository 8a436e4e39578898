"""Storage: round trip, views for later stages, refusal of corrupt/truncated files, resume."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from icwm_mj.collect.datasets import CollectSpec, collect, collect_to
from icwm_mj.collect.storage import DatasetFileError, load_dataset, save_dataset


@pytest.fixture(scope="module")
def saved(tmp_path_factory, expert):
    path = tmp_path_factory.mktemp("ds") / "d.arrow"
    ds = collect(CollectSpec("navigation", "train", sigma=0.5, transitions=700, batch=4), expert("navigation"),
                 progress=False)
    save_dataset(ds, path)
    return ds, path


def test_round_trip_and_manifest(saved):
    ds, path = saved
    back = load_dataset(path)
    for k in ("states", "actions", "rewards", "terminated", "truncated", "random", "offsets"):
        assert np.array_equal(getattr(back, k), getattr(ds, k), equal_nan=True), k
    assert np.array_equal(back.obs, ds.obs.astype(np.float32))
    m = json.loads(path.with_suffix(".json").read_text())
    assert m["transitions"] == 700 and m["episodes"] == ds.n_episodes
    assert m["env"] == "navigation" and m["sigma"] == 0.5 and m["obs_mode"] == "full"
    assert m["expert_id"] == "test/go-to-goal/navigation" and len(m["layout_hash"]) == 16
    assert [v["name"] for v in m["state_schema"]] == list(ds.schema.names)
    assert [v["name"] for v in m["action_schema"]] == ["agent0.ux", "agent0.uy", "agent1.ux", "agent1.uy"]
    assert m["config"]["spec"]["transitions"] == 700 and m["schema_version"] == 1


def test_views_padded_transitions_pcmci(saved):
    ds, _ = saved
    pad = ds.padded()
    E, T = ds.n_episodes, int(ds.lengths.max())
    assert pad["states"].shape == (E, T + 1, 40) and pad["actions"].shape == (E, T, 4)
    for e in range(E):
        n = pad["lengths"][e]
        assert not np.isnan(pad["states"][e, :n + 1]).any() and np.isnan(pad["states"][e, n + 1:]).all()
    tr = ds.transitions()
    assert tr.n == 700 and tr.state_names == ds.schema.names
    e1 = ds.episode(1)
    rows = np.flatnonzero(tr.episode_ids == 1)
    assert np.array_equal(tr.states[rows], e1["states"][:-1]) and np.array_equal(tr.next_states[rows], e1["states"][1:])
    eps, names = ds.pcmci_episodes(reward=True)
    assert len(eps) == E and [len(x) for x in eps] == ds.lengths.tolist()
    assert len(names) == 40 + 4 + 1 and all(x.shape[1] == 45 for x in eps)
    assert not any(np.isnan(x).any() for x in eps)


def test_first_episodes_keeps_whole_leading_episodes(saved):
    ds, _ = saved
    lengths = ds.lengths.tolist()
    budget = lengths[0] + lengths[1] + lengths[2] // 2          # room for two whole episodes
    head = ds.first_episodes(budget)
    assert head.n_episodes == 2 and head.n_transitions == lengths[0] + lengths[1]
    for e in range(2):
        for k, v in ds.episode(e).items():
            assert np.array_equal(head.episode(e)[k], v, equal_nan=True), k
    assert ds.first_episodes(1).n_episodes == 1                   # at least one episode
    assert ds.first_episodes(ds.n_transitions) is ds
    with pytest.raises(ValueError, match="max_transitions"):
        ds.first_episodes(0)


def _copy(path, tmp_path):
    dst = tmp_path / "copy.arrow"
    dst.write_bytes(path.read_bytes())
    dst.with_suffix(".json").write_text(path.with_suffix(".json").read_text())
    return dst


def test_corrupt_file_is_refused(saved, tmp_path):
    dst = _copy(saved[1], tmp_path)
    data = bytearray(dst.read_bytes())
    data[len(data) // 2] ^= 0xFF
    dst.write_bytes(bytes(data))
    with pytest.raises(DatasetFileError, match="sha256.*corrupt") as info:
        load_dataset(dst)
    assert info.value.field == "sha256"


def test_truncated_file_is_refused(saved, tmp_path):
    dst = _copy(saved[1], tmp_path)
    dst.write_bytes(dst.read_bytes()[:-100])
    with pytest.raises(DatasetFileError, match="truncated") as info:
        load_dataset(dst)
    assert info.value.field == "bytes"


def test_missing_or_broken_manifest_is_refused(saved, tmp_path):
    dst = _copy(saved[1], tmp_path)
    dst.with_suffix(".json").write_text("{not json")
    with pytest.raises(DatasetFileError, match="not valid JSON"):
        load_dataset(dst)
    os.remove(dst.with_suffix(".json"))
    with pytest.raises(DatasetFileError, match="manifest.*missing"):
        load_dataset(dst)


def test_resume_reuses_and_refuses_other_config(tmp_path, expert):
    spec = CollectSpec("give_way", "train", sigma=0.5, transitions=300, batch=2)
    path = tmp_path / "g.arrow"
    first = collect_to(path, spec, expert("give_way"), progress=False)
    stamp = path.stat().st_mtime_ns
    again = collect_to(path, spec, expert("give_way"), progress=False)
    assert path.stat().st_mtime_ns == stamp and again.manifest["sha256"] == first.manifest["sha256"]
    path.write_bytes(path.read_bytes()[:50])                 # a damaged file is collected again
    fixed = collect_to(path, spec, expert("give_way"), progress=False)
    assert fixed.manifest["sha256"] == first.manifest["sha256"] and load_dataset(path).n_transitions == 300
    other = CollectSpec("give_way", "train", sigma=0.25, transitions=300, batch=2)
    with pytest.raises(ValueError, match="different config"):
        collect_to(path, other, expert("give_way"), progress=False)
    assert collect_to(path, other, expert("give_way"), progress=False, overwrite=True).manifest["sigma"] == 0.25
