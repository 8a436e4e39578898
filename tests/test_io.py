"""icwm_mj.io: atomic writes, stale temp files, and the one self-hashed manifest format."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import pytest

from icwm_mj.io import (
    MANIFEST_HASH,
    CheckpointError,
    ManifestError,
    atomic_write_bytes,
    read_checkpoint,
    read_manifest,
    remove_stale_temps,
    verify_data,
    write_manifest,
)

CONTENT = {"format": "test/x", "schema_version": 1, "env": "navigation", "sigma": 0.5, "expert_id": "e",
           "state_schema": [{"name": "agent0.x"}, {"name": "agent0.y"}], "nested": {"a": [1, 2.5, None]}}


def _edit(path, fn):
    data = json.loads(path.read_text())
    fn(data)
    path.write_text(json.dumps(data))


def test_round_trip_returns_content(tmp_path):
    back = write_manifest(tmp_path / "m.json", CONTENT)
    assert back == CONTENT
    assert read_manifest(tmp_path / "m.json", format="test/x", schema_version=1) == CONTENT


@pytest.mark.parametrize("field, value", [
    ("sigma", math.nan), ("sigma", 0.25), ("env", "give_way"), ("expert_id", "other"),
    ("state_schema", [{"name": "agent0.y"}, {"name": "agent0.x"}]),   # swapped names
    ("nested", {"a": [1, 2.5]}),
])
def test_any_edit_is_refused_naming_the_field(tmp_path, field, value):
    path = tmp_path / "m.json"
    write_manifest(path, CONTENT)
    _edit(path, lambda d: d.__setitem__(field, value))
    with pytest.raises(ManifestError, match="edited") as info:
        read_manifest(path)
    assert info.value.field == field


def test_added_removed_and_hash_edits_are_refused(tmp_path):
    path = tmp_path / "m.json"
    write_manifest(path, CONTENT)
    _edit(path, lambda d: d.__setitem__("extra", 1))
    with pytest.raises(ManifestError, match="added") as info:
        read_manifest(path)
    assert info.value.field == "extra"
    write_manifest(path, CONTENT)
    _edit(path, lambda d: d.pop("env"))
    with pytest.raises(ManifestError, match="removed") as info:
        read_manifest(path)
    assert info.value.field == "env"
    write_manifest(path, CONTENT)
    _edit(path, lambda d: d.__setitem__(MANIFEST_HASH, "0" * 64))
    with pytest.raises(ManifestError) as info:
        read_manifest(path)
    assert info.value.field == MANIFEST_HASH
    # editing a field together with its field hash is still caught by the whole-manifest hash
    write_manifest(path, CONTENT)
    from icwm_mj.io import _digest
    _edit(path, lambda d: (d.__setitem__("env", "x"), d["field_sha256"].__setitem__("env", _digest("x")[:16])))
    with pytest.raises(ManifestError) as info:
        read_manifest(path)
    assert info.value.field == MANIFEST_HASH


def test_unsealed_wrong_format_missing_and_broken(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(CONTENT))
    with pytest.raises(ManifestError, match="no self-hash"):
        read_manifest(path)
    write_manifest(path, CONTENT)
    with pytest.raises(ManifestError) as info:
        read_manifest(path, format="test/y")
    assert info.value.field == "format"
    with pytest.raises(ManifestError) as info:
        read_manifest(path, schema_version=2)
    assert info.value.field == "schema_version"
    with pytest.raises(ManifestError, match="missing"):
        read_manifest(tmp_path / "none.json")
    path.write_text("{not json")
    with pytest.raises(ManifestError, match="not valid JSON"):
        read_manifest(path)
    with pytest.raises(ValueError, match="reserved"):
        write_manifest(path, {MANIFEST_HASH: 1})


def test_verify_data(tmp_path):
    import hashlib
    blob = b"abc" * 100
    path = atomic_write_bytes(tmp_path / "d.bin", blob)
    digest = hashlib.sha256(blob).hexdigest()
    verify_data(path, digest, len(blob))
    with pytest.raises(ManifestError) as info:
        verify_data(path, digest, len(blob) + 1)
    assert info.value.field == "bytes"
    path.write_bytes(blob[:-1] + b"x")
    with pytest.raises(ManifestError) as info:
        verify_data(path, digest, field="weights_sha256")
    assert info.value.field == "weights_sha256"
    with pytest.raises(ManifestError, match="missing"):
        verify_data(tmp_path / "gone.bin", digest)


def test_read_checkpoint_names_the_field(tmp_path):
    """One reader for every checkpoint folder (world models, spine-and-cloud flows): the manifest and
    the blob's bytes when they match, else a CheckpointError naming the path, schema or hash field."""
    import hashlib
    blob = b"weights" * 50
    atomic_write_bytes(tmp_path / "w.pt", blob)
    write_manifest(tmp_path / "manifest.json", {"schema_version": 3, "w_sha256": hashlib.sha256(blob).hexdigest()})
    manifest, data = read_checkpoint(tmp_path, "w.pt", "w_sha256", schema_version=3)
    assert data == blob and manifest["schema_version"] == 3
    with pytest.raises(CheckpointError, match=r"^schema_version: "):
        read_checkpoint(tmp_path, "w.pt", "w_sha256", schema_version=4)
    with pytest.raises(CheckpointError, match=r"^path: cannot read spine-cloud checkpoint at .*gone"):
        read_checkpoint(tmp_path / "gone", "w.pt", "w_sha256", schema_version=3, what="spine-cloud checkpoint")
    (tmp_path / "w.pt").write_bytes(blob[:-1] + b"x")
    with pytest.raises(CheckpointError, match=r"^w_sha256: .*corrupt or replaced"):
        read_checkpoint(tmp_path, "w.pt", "w_sha256", schema_version=3)
    (tmp_path / "w.pt").unlink()
    with pytest.raises(CheckpointError, match=r"^path: cannot read checkpoint at "):
        read_checkpoint(tmp_path, "w.pt", "w_sha256", schema_version=3)


def test_stale_temp_of_a_dead_writer_is_removed_a_live_ones_kept(tmp_path):
    target = tmp_path / "d.arrow"
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    dead_pid = int(dead.stdout)                        # that process has exited
    stale = tmp_path / f".d.arrow.{dead_pid}.abc123.tmp"
    stale.write_bytes(b"x" * 1000)
    live = tmp_path / f".d.arrow.{os.getppid()}.def456.tmp"   # our parent is alive
    live.write_bytes(b"y")
    other = tmp_path / f".e.arrow.{dead_pid}.abc123.tmp"      # another target's: not ours to touch
    other.write_bytes(b"z")
    atomic_write_bytes(target, b"data")
    assert not stale.exists() and live.exists() and other.exists()
    assert target.read_bytes() == b"data"
    assert remove_stale_temps(target) == []
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(["d.arrow", live.name, other.name])


# ---------------------------------------------------------------------- the artifacts that use it
def _tiny_icwm(tmp_path):
    import numpy as np

    from icwm_mj.models import ModelConfig, TrainConfig, Transitions, make_model
    rng = np.random.default_rng(0)
    s, a = rng.normal(size=(200, 2)), rng.normal(size=(200, 1))
    nxt = s * 0.9 + 0.5 * a
    data = Transitions(s, a, nxt, np.arange(200) // 20, ("agent0.x", "agent0.y"), ("agent0.ux",))
    model = make_model("icwm", ModelConfig(), TrainConfig(epochs=1, batch_size=64, progress=False))
    model.fit(data, data, np.full((3, 2), 0.8))
    return model.save(tmp_path / "ckpt")


@pytest.mark.parametrize("edit, field", [
    (lambda d: d.__setitem__("kind", "awm"), "kind"),
    (lambda d: d.__setitem__("state_names", d["state_names"][::-1]), "state_names"),
    (lambda d: d["state_names"].pop(), "state_names"),
    (lambda d: d["model_config"].__setitem__("bogus", 1), "model_config"),
])
def test_edited_checkpoint_manifest_is_refused(tmp_path, edit, field):
    from icwm_mj.models import CheckpointError, load_model
    ckpt = _tiny_icwm(tmp_path)
    load_model(ckpt)
    _edit(ckpt / "manifest.json", edit)
    with pytest.raises(CheckpointError, match=f"{field}: .*edited"):
        load_model(ckpt)


def test_edited_dataset_manifest_is_refused(tmp_path):
    import numpy as np

    from icwm_mj.collect.storage import Dataset, DatasetFileError, load_dataset, save_dataset
    from icwm_mj.envs.schema import Schema, Var
    F = 4
    ds = Dataset(states=np.zeros((F, 1)), obs=np.zeros((F, 1, 1), np.float32), actions=np.zeros((F, 1)),
                 rewards=np.zeros((F, 1)), terminated=np.zeros(F, bool), truncated=np.zeros(F, bool),
                 random=np.zeros((F, 1), bool), offsets=np.array([0, F]),
                 schema=Schema((Var("agent0.x", "position", 0),)),
                 action_schema=Schema((Var("agent0.ux", "action", 0),)), manifest={"sigma": 0.5, "env": "x"})
    path = tmp_path / "d.arrow"
    save_dataset(ds, path)
    assert load_dataset(path).manifest["sigma"] == 0.5
    _edit(path.with_suffix(".json"), lambda d: d.__setitem__("sigma", math.nan))
    with pytest.raises(DatasetFileError, match="edited") as info:
        load_dataset(path)
    assert info.value.field == "sigma"


def test_committed_expert_manifests_are_sealed():
    from pathlib import Path
    root = Path(__file__).resolve().parents[1] / "assets" / "experts"
    paths = sorted(root.glob("*/manifest.json"))
    assert paths
    for p in paths:
        assert read_manifest(p)["policy_sha256"]


@pytest.mark.parametrize("target, edit, field", [
    ("manifest.json", lambda d: d["flow_config"].__setitem__("bins", 4), "flow_config"),
    ("manifest.json", lambda d: d.__setitem__("spine_kind", "awm"), "spine_kind"),
    ("spine/manifest.json", lambda d: d.__setitem__("kind", "awm"), "kind"),
])
def test_edited_flow_checkpoint_is_refused(tmp_path, target, edit, field):
    from icwm_mj.models import CheckpointError, FlowConfig, SpineCloud, TrainConfig
    from icwm_mj.models.base import load_model
    ckpt = _tiny_icwm(tmp_path)
    import numpy as np

    from icwm_mj.models import Transitions
    rng = np.random.default_rng(1)
    s, a = rng.normal(size=(200, 2)), rng.normal(size=(200, 1))
    data = Transitions(s, a, 0.9 * s + 0.5 * a + 0.1 * rng.normal(size=(200, 2)), np.arange(200) // 20,
                       ("agent0.x", "agent0.y"), ("agent0.ux",))
    cloud = SpineCloud(load_model(ckpt), FlowConfig(transforms=1, hidden_features=(8,)),
                       TrainConfig(epochs=1, progress=False)).fit(data, data)
    out = cloud.save(tmp_path / "cloud")
    SpineCloud.load(out)
    _edit(out / target, edit)
    with pytest.raises(CheckpointError, match=f"{field}: .*edited"):
        SpineCloud.load(out)


def test_resume_does_not_keep_an_edited_manifest(tmp_path):
    from icwm_mj.collect.datasets import CollectSpec, collect_to
    from icwm_mj.collect.storage import load_dataset
    from icwm_mj.experts import load_expert
    spec = CollectSpec("give_way", "train", sigma=0.5, transitions=200, batch=2)
    expert = load_expert("give_way", kind="scripted")
    path = tmp_path / "g.arrow"
    first = collect_to(path, spec, expert, progress=False)
    _edit(path.with_suffix(".json"), lambda d: d.__setitem__("sigma", 0.9))
    again = collect_to(path, spec, expert, progress=False)              # refused, so collected again
    assert again.manifest["sigma"] == 0.5 and load_dataset(path).manifest["sigma"] == 0.5
    assert again.manifest["sha256"] == first.manifest["sha256"]           # same seed, same bytes


def test_a_writer_killed_mid_write_leaves_a_temp_the_next_write_removes(tmp_path):
    target = tmp_path / "big.arrow"
    code = ("import os, signal, icwm_mj.io as io\n"
            "os.replace = lambda *a: os.kill(os.getpid(), signal.SIGKILL)\n"   # die just before the rename
            f"io.atomic_write_bytes({str(target)!r}, b'x' * (1 << 20))\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True)
    assert proc.returncode == -9
    left = list(tmp_path.glob(".big.arrow.*.tmp"))
    assert len(left) == 1 and left[0].stat().st_size == 1 << 20 and not target.exists()
    atomic_write_bytes(target, b"done")
    assert not list(tmp_path.glob(".big.arrow.*.tmp")) and target.read_bytes() == b"done"


def test_one_checkpoint_error_for_every_checkpoint():
    from icwm_mj.experts import mappo
    from icwm_mj.io import CheckpointError
    from icwm_mj.models import CheckpointError as ModelCheckpointError
    assert mappo.CheckpointError is ModelCheckpointError is CheckpointError
    assert issubclass(CheckpointError, ValueError)
