"""experiments.run end to end on a tiny give_way grid (real stages): outputs, resume, kill -9."""

import json
import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from experiments.run import main

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "tests" / "sweep" / "tiny_give_way.toml"      # presets tiny, tiny2


@pytest.fixture(scope="module")
def tiny_profile_file() -> Path:
    return TINY


def _args(profile_file, out, *extra, profile="tiny"):
    return ["--env", "give_way", "--profile", profile, "--profile-file", str(profile_file), "--out", str(out),
            "--no-progress", *extra]


def _table(out) -> list[dict]:
    return pq.read_table(Path(out) / "give_way" / "tiny" / "results.parquet").to_pylist()


@pytest.fixture(scope="module")
def tiny_run(tiny_profile_file, tmp_path_factory):  # noqa: F811
    out = tmp_path_factory.mktemp("runs")
    assert main(_args(tiny_profile_file, out, "--executor", "serial")) == 0
    return out


def test_outputs(tiny_run):
    d = tiny_run / "give_way" / "tiny"
    rows = _table(tiny_run)
    kinds = {r["row_kind"] for r in rows}
    assert kinds == {"model", "discovery", "coverage"}
    cov = [r for r in rows if r["row_kind"] == "coverage"]
    assert {(r["sigma"], r["eval_set"], r["metric"]) for r in cov} == {
        (s, e, m) for s in (0.5, 0.99) for e in ("adversarial", "random")
        for m in ("nn_distance_median", "nn_distance_p90")}
    by = {(r["sigma"], r["eval_set"], r["metric"]): r["value"] for r in cov}
    assert all(0 <= by[(s, e, "nn_distance_median")] <= by[(s, e, "nn_distance_p90")] for s, e, _ in by)
    model = [r for r in rows if r["row_kind"] == "model"]
    assert {r["model"] for r in model} == {"awm", "icwm"}
    assert {r["eval_set"] for r in model} == {"adversarial", "random"}
    assert {r["metric"] for r in model} == {"mse", "delta_variance", "rel_sigma05", "persistence_ratio"}
    assert {r["seed"] for r in model if r["member"] >= 0} == {0, 1}          # K = 2 ensemble members
    for r in model:
        if r["metric"] in ("mse", "delta_variance"):
            assert r["value"] > 0 and r["persistence"] > 0 and r["linear"] > 0
        assert r["graph_error"] is not None and r["graph_algorithm"] == "pcmciplus"
    rel = [r for r in model if r["metric"] == "rel_sigma05" and r["sigma"] == 0.5]
    assert rel and all(abs(r["value"]) < 1e-12 for r in rel)                 # σ = 0.5 is its own reference
    disc = [r for r in rows if r["row_kind"] == "discovery" and r["metric"] == "normalized_spectral"]
    assert sorted(r["sigma"] for r in disc) == [0.5, 0.99] and all(0 <= r["value"] <= 1 for r in disc)
    assert (d / "results.csv").read_text().splitlines()[0].startswith('"row_kind","env","obs"')
    for name in ("fig3a_graph_error", "fig3b_adversarial", "fig3d_error_vs_graph", "fig3e_common_cause",
                 "sweep_full_normal"):
        assert (d / "figures" / f"{name}.png").stat().st_size > 1000
        assert (d / "figures" / f"{name}.pdf").exists()
    report = (d / "report.md").read_text()
    for claim in ("C3", "C4", "C5"):
        assert f"### {claim}" in report
    assert report.count("Verdict: **") == 3 and "Status: **complete**" in report


def test_dry_run_counts_and_estimates(tiny_run, tiny_profile_file, capsys):
    assert main(_args(tiny_profile_file, tiny_run, "--dry-run")) == 0
    out = capsys.readouterr().out
    assert "model          4 cells  done     4" in out and "measured rate" in out
    assert main(_args(tiny_profile_file, tiny_run, "--dry-run", profile="tiny2")) == 0   # one more σ
    out = capsys.readouterr().out
    assert "model          6 cells  done     4" in out and "pending     2" in out


def test_the_index_resolves_labels_to_cell_folders(tiny_run, tiny_profile_file, capsys):
    import csv

    index = list(csv.DictReader(open(tiny_run / "give_way" / "tiny" / "index.csv")))
    assert {r["status"] for r in index} == {"done"}
    assert len(index) == len({r["key"] for r in index}) and all(Path(r["path"]).is_dir() for r in index)
    for terms, artifact in ((["stage=dataset", "kind=train", "sigma=0.5", "replicate=0"], "data.arrow"),
                            (["stage=model", "model=icwm", "sigma=0.99"], "model"),
                            (["stage=discovery", "algorithm=pcmciplus", "sigma=0.5"], "done.json")):
        assert main(_args(tiny_profile_file, tiny_run, "--where", *terms)) == 0
        paths = capsys.readouterr().out.split()
        assert len(paths) == 1 and (Path(paths[0]) / artifact).exists(), (terms, paths)
        row = next(r for r in index if r["path"] == paths[0])      # the printed path is the index's
        assert row["stage"] == terms[0].split("=")[1]
    assert main(_args(tiny_profile_file, tiny_run, "--ls", "--where", "stage=model")) == 0
    table = capsys.readouterr().out.splitlines()
    assert table[0].split()[:2] == ["stage", "env"] and len(table) == 1 + 4          # 2 σ x {awm, icwm}
    for bad in (["nope=1"], ["stage=dataset", "sigma=0.33"]):                    # unknown column; no match
        assert main(_args(tiny_profile_file, tiny_run, "--where", *bad)) == 2
        assert "experiments.run: --where" in capsys.readouterr().err


def test_rates_from_a_results_folder_or_an_error(tiny_run, tiny_profile_file, tmp_path, capsys):
    rates = json.loads((tiny_run / "give_way" / "tiny" / "rates.json").read_text())["rates"]
    assert rates["model:icwm"]["units"] > 0 and rates["model:icwm"]["seconds_per_unit"] > 0
    fresh = tmp_path / "fresh"          # an empty store: the estimate comes from the results folder
    assert main(_args(tiny_profile_file, fresh, "--dry-run", "--rates-from", str(tiny_run / "give_way" / "tiny"))) == 0
    model_line = next(x for x in capsys.readouterr().out.splitlines() if x.strip().startswith("model "))
    assert "done     0" in model_line and "(measured rate)" in model_line
    assert main(_args(tiny_profile_file, fresh, "--dry-run", "--rates-from", str(tmp_path / "typo"))) == 2
    assert "--rates-from" in capsys.readouterr().err and not (fresh / "give_way").exists()


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_same_table(tiny_run, tiny_profile_file, tmp_path, capsys):
    out = tmp_path / "killed"
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, "-m", "experiments.run", *_args(tiny_profile_file, out, "--executor", "serial")]
    proc = subprocess.Popen(cmd, cwd=REPO, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.time() + 240
    while time.time() < deadline and len(list(out.glob("cells/*/*/done.json"))) < 6:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    done = list(out.glob("cells/*/*/done.json"))
    assert 6 <= len(done) < 19, "the kill should land mid-sweep"      # 19 cells in all
    for p in done:                       # nothing that looks finished is incomplete
        rec = json.loads(p.read_text())
        for name, meta in rec["files"].items():
            assert (p.parent / name).stat().st_size == meta["size"]
    assert main(_args(tiny_profile_file, out, "--executor", "serial")) == 0
    assert _table(out) == _table(tiny_run)
    capsys.readouterr()
    assert main(_args(tiny_profile_file, out, "--executor", "serial")) == 0      # and once more: all cached
    assert "ran 0 cells" in capsys.readouterr().out and _table(out) == _table(tiny_run)
    report = (out / "give_way" / "tiny" / "report.md").read_text()
    assert "(killed)" in report


@pytest.mark.slow
def test_local_pool_matches_serial(tiny_run, tiny_profile_file, tmp_path):
    assert main(_args(tiny_profile_file, tmp_path, "--executor", "local", "--workers", "2")) == 0
    a, b = _table(tmp_path), _table(tiny_run)
    assert a == b


def test_device_flag_trains_the_model_cells_there_and_records_it(tiny_run, tiny_profile_file, tmp_path, monkeypatch,
                                                                  capsys):
    import torch

    monkeypatch.setenv("ICWM_DEVICE", "")          # undone after the test: main sets it for its workers
    assert main(_args(tiny_profile_file, tmp_path, "--executor", "local", "--workers", "2", "--device", "cpu")) == 0
    assert _table(tmp_path) == _table(tiny_run)    # the same cells, keys and numbers
    outs = [json.loads(p.read_text())["outputs"] for p in (tmp_path / "cells" / "model").glob("*/done.json")]
    assert len(outs) >= 4 and {o["device"] for o in outs} == {"cpu"}
    if not torch.cuda.is_available():
        capsys.readouterr()
        assert main(_args(tiny_profile_file, tmp_path / "cuda", "--device", "cuda")) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert err == ["experiments.run: --device cuda: no CUDA device is available here"]
        assert not (tmp_path / "cuda").exists()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _alive_nodes(ray, address: str, want: int, timeout: float = 60.0) -> list[str]:
    """Connect as a client until ``want`` nodes are alive; their ids."""
    ray.init(address=address, log_to_driver=False)
    try:
        t0 = time.time()
        while True:
            nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"]]
            if len(nodes) >= want or time.time() - t0 > timeout:
                return nodes
            time.sleep(0.5)
    finally:
        ray.shutdown()


def test_ray_two_node_cluster_matches_local(tiny_run, tiny_profile_file, tmp_path, monkeypatch):
    """A head and a worker node started as separate processes (`ray start --head`, `ray start
    --address`), one CPU each; the sweep runs on them through --executor ray --address with a shared
    --out, its table equals the local run's, both nodes ran cells, and the nodes are stopped."""
    ray = pytest.importorskip("ray")      # `make test` installs the [ray] extra, so CI runs this
    temp = Path(tempfile.mkdtemp(prefix="ray", dir="/tmp"))     # short: Ray's socket paths are < 108 chars
    address = f"127.0.0.1:{_free_port()}"
    (temp / "token").write_text(secrets.token_hex(32))          # Ray's token authentication (on by default)
    for k, v in (("RAY_AUTH_TOKEN_PATH", str(temp / "token")), ("RAY_USAGE_STATS_ENABLED", "0")):
        monkeypatch.setenv(k, v)                                 # for the nodes and this client
    env = dict(os.environ)
    ray_cli = str(Path(sys.executable).with_name("ray"))
    common = ["--num-cpus", "1", "--block", "--disable-usage-stats"]
    nodes: list[subprocess.Popen] = []

    def start(*args: str) -> None:
        nodes.append(subprocess.Popen([ray_cli, "start", *args, *common], env=env, start_new_session=True,
                                      stdout=(temp / f"node{len(nodes)}.log").open("w"), stderr=subprocess.STDOUT))
    try:
        start("--head", "--port", address.split(":")[1], "--include-dashboard", "false", "--temp-dir", str(temp))
        assert len(_alive_nodes(ray, address, 1)) == 1
        start("--address", address)
        ids = _alive_nodes(ray, address, 2)
        assert len(ids) == 2, ids
        assert main(_args(tiny_profile_file, tmp_path, "--executor", "ray", "--address", address,
                          "--workers", "2")) == 0
        a, b = _table(tmp_path), _table(tiny_run)
        assert len(a) == len(b) and a == b
        assert np.all(np.isfinite([r["value"] for r in a if r["metric"] == "mse"]))
        ran_on = {json.loads(p.read_text()).get("node") for p in tmp_path.glob("cells/*/*/done.json")}
        assert ran_on == set(ids), (ran_on, ids)                 # every cell on a node, and both nodes used
    finally:
        for p in reversed(nodes):                                # --block: SIGTERM stops the node's processes
            os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=60)
        time.sleep(1)
        left = subprocess.run(["pgrep", "-f", str(temp)], capture_output=True, text=True).stdout.split()
        shutil.rmtree(temp, ignore_errors=True)
    assert not left, f"ray processes left running: {left}"


def test_unknown_analysis_is_refused_before_any_cell_runs(tiny_profile_file, tmp_path):
    for extra, field in ((("--analysis", "bogus"), "--analysis"),
                         (("--analysis", "all", "--analysis-replicates", "nope=1"), "--analysis-replicates"),
                         (("--analysis", "all", "--analysis-replicates", "0"), "--analysis-replicates")):
        with pytest.raises(SystemExit, match=field):
            main(_args(tiny_profile_file, tmp_path / "out", *extra))
        assert not (tmp_path / "out").exists()          # nothing written


def test_bad_env_and_missing_ray_are_one_line_and_write_nothing(tiny_profile_file, tmp_path, capsys, monkeypatch):
    from experiments.analyses import main as analyses_main

    with pytest.raises(SystemExit) as exit_run:          # argparse's choices: usage and exit 2
        main(["--env", "nope", "--profile", "smoke", "--out", str(tmp_path / "a")])
    assert exit_run.value.code == 2
    capsys.readouterr()
    assert analyses_main(["--env", "nope", "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nope" in err[0]
    monkeypatch.setitem(sys.modules, "ray", None)        # Ray absent: `import ray` raises ImportError
    assert main(_args(tiny_profile_file, tmp_path / "c", "--executor", "ray")) == 2
    assert capsys.readouterr().err.strip().splitlines() == [
        "experiments.run: --executor ray needs Ray: pip install -e '.[ray]'"]
    assert not any((tmp_path / d).exists() for d in "abc")


def test_bad_flags_out_and_profile_values_are_one_line_before_anything_is_written(tiny_profile_file, tmp_path,
                                                                                   capsys):
    afile = tmp_path / "afile"
    afile.write_text("not a folder")
    bad_toml = tmp_path / "bad.toml"
    bad_toml.write_text(TINY.read_text().replace("transitions = 480", "transitions = -1500"))
    cases = [(_args(tiny_profile_file, afile), "is not a directory"),
             (_args(tiny_profile_file, afile / "sub"), "is not a directory"),
             (_args(tiny_profile_file, tmp_path / "w", "--workers", "0"), "--workers must be >= 1"),
             (_args(tiny_profile_file, tmp_path / "b", "--budget-minutes", "0"), "--budget-minutes must be > 0"),
             (_args(bad_toml, tmp_path / "t"), "regimes.normal.transitions"),
             (_args(tiny_profile_file, tmp_path / "p", profile="smokey"), "preset 'smokey'")]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "bad.toml"]      # nothing written
    if os.geteuid() != 0:                                    # root may write anywhere
        ro = tmp_path / "ro"
        ro.mkdir(mode=0o500)
        assert main(_args(tiny_profile_file, ro)) == 2 and "is not writable" in capsys.readouterr().err


def test_a_time_budget_leaves_cells_for_the_next_run(tiny_run, tiny_profile_file, tmp_path, capsys):
    """--budget-minutes starts only the cells estimated to end within it. With rates that price a
    model cell at a day per unit, a 10-minute budget runs the datasets, masks and baselines and
    leaves the 4 model cells and their 4 evaluations: exit 3, the table of the cells done (no model
    rows), a report that is not complete, the analyses not run. The same command without the
    budget then finishes the grid, and its table equals the one-shot run's."""
    rates = tmp_path / "rates"
    rates.mkdir()
    (rates / "rates.json").write_text(json.dumps(
        {"rates": {f"model:{m}": {"seconds": 86400.0, "units": 1.0} for m in ("awm", "icwm")}}))
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(_args(tiny_profile_file, out, "--executor", "serial", "--budget-minutes", "10",
                      "--rates-from", str(rates), "--analysis", "all")) == 3
    printed = capsys.readouterr().out
    assert "time budget reached: 8 cells left for the next run" in printed
    assert "analyses wait for the 8 cells left" in printed
    rows = _table(out)
    assert not [r for r in rows if r["row_kind"] == "model"]
    assert {r["row_kind"] for r in rows} == {"discovery", "coverage"}
    assert "Status: **complete**" not in (out / "give_way" / "tiny" / "report.md").read_text()
    assert main(_args(tiny_profile_file, out, "--executor", "serial")) == 0
    assert "ran 8 cells" in capsys.readouterr().out
    assert _table(out) == _table(tiny_run)
    # a budget shorter than any cell still starts a run's first cell: every run makes progress
    assert main(_args(tiny_profile_file, tmp_path / "short", "--executor", "serial", "--budget-minutes", "1e-4")) == 3
    assert "ran 1 cells" in capsys.readouterr().out


def test_a_second_sweep_on_the_same_out_is_refused(tiny_run, tiny_profile_file, capsys):
    from icwm_mj.sweep.cells import CellStore

    with CellStore(tiny_run).lock():                         # a sweep in progress
        assert main(_args(tiny_profile_file, tiny_run)) == 2
        assert "in use by a sweep" in capsys.readouterr().err
        assert main(_args(tiny_profile_file, tiny_run, "--report-only")) == 0    # reading needs no lock


def test_a_run_killed_before_its_first_heartbeat_has_no_negative_wall_time():
    from experiments.run import invocations
    from icwm_mj.sweep.plan import Plan

    class _Store:
        def path(self, c):
            return Path("/nonexistent")

    log = [{"event": "start", "id": "a", "time": 1.8e9}]      # killed at once: no heartbeat, no cell
    [rec] = invocations(log, _Store(), Plan(None, []))
    assert rec["wall_seconds"] == 0.0
