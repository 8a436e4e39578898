import json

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
