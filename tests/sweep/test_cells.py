import json
import time

from icwm_mj.io import atomic_write_text
from icwm_mj.sweep.cells import Cell, CellStore, execute_cell


def _write(cell, folder, inputs):
    atomic_write_text(folder / "out.txt", json.dumps(cell.config))
    print("hello from the stage")
    return {"n": cell.config["n"]}


def test_key_is_content_addressed():
    a = Cell("model", {"n": 1, "_units": 5}, {"train": "k1"}, label="x")
    assert a.key == Cell("model", {"n": 1, "_units": 99}, {"train": "k1"}, label="other").key  # hints, labels
    assert a.key != Cell("model", {"n": 2}, {"train": "k1"}).key
    assert a.key != Cell("model", {"n": 1}, {"train": "k2"}).key
    assert a.key != Cell("evaluate", {"n": 1}, {"train": "k1"}).key


def test_config_first_done_last_and_cache(tmp_path):
    cell = Cell("dataset", {"n": 3})
    res = execute_cell(cell, tmp_path, _write)
    assert res["status"] == "done"
    d = CellStore(tmp_path).path(cell)
    assert json.loads((d / "config.json").read_text())["config"] == {"n": 3}
    done = json.loads((d / "done.json").read_text())
    assert done["outputs"] == {"n": 3} and "out.txt" in done["files"]
    assert "hello from the stage" in (d / "log.txt").read_text()
    assert d.joinpath("done.json").stat().st_mtime >= d.joinpath("out.txt").stat().st_mtime
    assert execute_cell(cell, tmp_path, _write)["status"] == "cached"


def test_interrupted_or_damaged_cell_reruns(tmp_path):
    cell = Cell("dataset", {"n": 4})
    store = CellStore(tmp_path)
    d = store.path(cell)
    d.mkdir(parents=True)                             # a run killed mid-cell: config, half an artifact
    (d / "config.json").write_text("{}")
    (d / "out.txt").write_text("half")
    assert store.status(cell) == "pending"
    assert execute_cell(cell, tmp_path, _write)["status"] == "done"
    assert (d / "out.txt").read_text() == json.dumps({"n": 4})
    (d / "out.txt").write_text("truncated")           # an artifact that no longer matches done.json
    assert store.status(cell) == "pending"
    assert execute_cell(cell, tmp_path, _write)["status"] == "done"


def test_failure_is_recorded_with_traceback(tmp_path):
    def boom(cell, folder, inputs):
        raise ValueError("bad field 'x'")

    cell = Cell("dataset", {"n": 5})
    res = execute_cell(cell, tmp_path, boom)
    assert res["status"] == "failed" and "bad field 'x'" in res["error"]
    store = CellStore(tmp_path)
    f = store.failure(cell)
    assert "Traceback" in f["traceback"] and store.status(cell) == "failed"
    assert not (store.path(cell) / "done.json").exists()
    assert execute_cell(cell, tmp_path, _write)["status"] == "done"     # the next run retries it
    assert store.failure(cell) is None


def _chain(root):
    """dataset -> model -> evaluate, each writing a number derived from its input's."""
    def stage(cell, folder, inputs):
        base = sum(json.loads((p / "out.txt").read_text())["v"] for p in inputs.values()) if inputs else 1.0
        atomic_write_text(folder / "out.txt", json.dumps({"v": base * 2.0 + cell.config["n"]}))
        return {}

    data = Cell("dataset", {"n": 1})
    model = Cell("model", {"n": 2}, {"train": data.key})
    ev = Cell("evaluate", {"n": 3}, {"model": model.key})
    for c in (data, model, ev):
        assert execute_cell(c, root, stage)["status"] == "done"
    return (data, model, ev), stage


def test_a_same_size_edit_is_caught_by_the_hash_and_healed_downstream(tmp_path):
    (data, model, ev), stage = _chain(tmp_path)
    store = CellStore(tmp_path)
    good = (store.path(ev) / "out.txt").read_text()
    art = store.path(data) / "out.txt"
    art.write_text(art.read_text().replace("3.0", "9.0"))        # same size, other value
    store = CellStore(tmp_path)                                  # a fresh reader (no cached hashes)
    assert [store.status(c) for c in (data, model, ev)] == ["pending"] * 3     # downstream stale too
    for c in (data, model, ev):                                  # the next run recomputes the chain
        assert execute_cell(c, tmp_path, stage)["status"] == "done"
    assert (store.path(ev) / "out.txt").read_text() == good
    assert [store.status(c) for c in (data, model, ev)] == ["done"] * 3


def test_an_edited_done_json_is_refused(tmp_path):
    (data, model, ev), _ = _chain(tmp_path)
    p = CellStore(tmp_path).path(model) / "done.json"
    rec = json.loads(p.read_text())
    rec["files"]["out.txt"]["sha256"] = "0" * 64                 # hide an edit by editing the hash too
    p.write_text(json.dumps(rec))
    store = CellStore(tmp_path)
    assert [store.status(c) for c in (data, model, ev)] == ["done", "pending", "pending"]


def test_a_recomputed_input_makes_its_consumers_stale(tmp_path):
    (data, model, ev), stage = _chain(tmp_path)
    import shutil

    shutil.rmtree(CellStore(tmp_path).path(data))                # the input is recomputed (new done.json)
    assert execute_cell(data, tmp_path, stage)["status"] == "done"
    store = CellStore(tmp_path)
    assert [store.status(c) for c in (data, model, ev)] == ["done", "pending", "pending"]


def test_a_recomputation_is_a_new_record_on_a_stopped_clock(tmp_path, monkeypatch):
    import shutil
    import time

    monkeypatch.setattr(time, "time", lambda: 1.8e9)              # a clock that cannot tell two runs apart
    monkeypatch.setattr(time, "gmtime", lambda *a: time.struct_time((2027, 1, 1, 0, 0, 0, 4, 1, 0)))
    (data, model, ev), stage = _chain(tmp_path)
    seal = CellStore(tmp_path).path(data) / "done.json"
    first = seal.read_bytes()
    shutil.rmtree(seal.parent)
    assert execute_cell(data, tmp_path, stage)["status"] == "done"
    assert seal.read_bytes() != first                              # its run id differs
    store = CellStore(tmp_path)
    assert [store.status(c) for c in (data, model, ev)] == ["done", "pending", "pending"]


def test_the_store_lock_admits_one_sweep(tmp_path):
    import subprocess
    import sys

    import pytest

    from icwm_mj.sweep.cells import StoreLocked

    store = CellStore(tmp_path)
    with store.lock():
        with pytest.raises(StoreLocked, match="in use by a sweep"):   # same process, second handle
            with CellStore(tmp_path).lock():
                pass
        other = subprocess.run([sys.executable, "-c", "import sys; from icwm_mj.sweep.cells import CellStore\n"
                                f"with CellStore({str(tmp_path)!r}).lock(): sys.exit(0)"], capture_output=True,
                               text=True)
        assert other.returncode != 0 and "in use by a sweep (pid" in other.stderr
    with CellStore(tmp_path).lock():                             # released
        pass


def test_two_processes_reaching_one_cell_compute_it_once(tmp_path):
    """Two analyses side by side may share a cell: the second waits for the first and finds it done
    (before the per-cell lock it deleted the folder the first was writing)."""
    import threading

    calls = []

    def slow(cell, folder, inputs):
        calls.append(folder)
        time.sleep(0.3)
        (folder / "out.txt").write_text("x")
        return {}

    cell = Cell("analysis:probe", {"n": 1}, {})
    results = []
    threads = [threading.Thread(target=lambda: results.append(execute_cell(cell, tmp_path, slow))) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert len(calls) == 1 and sorted(r["status"] for r in results) == ["cached", "done"]
    assert (CellStore(tmp_path).path(cell) / "out.txt").read_text() == "x"
    assert CellStore(tmp_path).done_record(cell) is not None
