"""experiments.analyses: every analysis on a tiny real sweep through ``experiments.run --analysis all``."""

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from experiments.analyses import ANALYSES, load_maps
from experiments.run import main

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "tests" / "sweep" / "tiny_give_way.toml"
NAMES = ("error-density", "layout-shift", "mask-ablation", "structure", "uncertainty")


def _args(out, *extra):
    return ["--env", "give_way", "--profile", "tiny", "--profile-file", str(TINY), "--out", str(out),
            "--no-progress", "--executor", "serial", *extra]


@pytest.fixture(scope="module")
def analysed(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    assert main(_args(out, "--analysis", "all")) == 0
    return out


def test_every_analysis_writes_its_files_rows_and_section(analysed):
    assert set(ANALYSES) == {*NAMES, "interventions"}
    d = analysed / "give_way" / "tiny"
    assert not (d / "interventions.json").exists()     # one ζ regime on this grid: nothing to compare
    for name in NAMES:
        assert (d / f"{name}.json").exists() and (d / f"{name}.csv").exists()
        assert any(p.name.startswith(name) for p in (d / "figures").glob("*.png")), name
    report = (d / "report.md").read_text()
    for title in ("Spatial error density", "layout shift", "Causal-mask ablation", "Structure vs error", "Uncertainty"):
        assert title in report
    assert "FAILED" not in report
    assert "**agree**" in report or "**disagree**" in report or "**inconclusive**" in report
    rows = pq.read_table(d / "results.parquet").to_pylist()
    kinds = {r["row_kind"] for r in rows}
    assert {"analysis:error-density", "analysis:layout-shift", "analysis:mask-ablation",
            "analysis:uncertainty"} <= kinds
    ed = [r for r in rows if r["metric"] == "error_density_err"]
    pages = sorted(p.name for p in (d / "figures").glob("error-density*.png"))   # one page per model
    assert pages == sorted(f"error-density-{m}.png" for m in {r["model"] for r in ed}), pages
    assert ed and all(r["value"] > 0 and r["persistence"] > 0 and r["linear"] > 0 for r in ed)
    abl = [r for r in rows if r["metric"] == "ablation_rel_error"]
    assert {r["mask"] for r in abl} == {"ground_truth", "discovered", "corrupted", "dense"}
    assert all(r["value"] > 0 and r["persistence"] > 0 for r in abl)


def test_error_maps_match_a_direct_computation(analysed):
    """The cached per-cell errors equal the model's error recomputed from the probe and the model."""
    from icwm_mj.collect import load_dataset
    from icwm_mj.evaluation.error_density import dynamic_dims
    from icwm_mj.models import load_model
    from icwm_mj.sweep import stages

    cells = analysed / "cells"
    d = next((cells / "analysis-error-map").iterdir())
    cfg = json.loads((d / "config.json").read_text())
    maps = load_maps(d)["model"]
    model = load_model(next(cells.glob(f"model/{cfg['inputs']['model']}")) / "model", device="cpu")
    train = stages.load_cell_dataset(next(cells.glob(f"dataset/{cfg['inputs']['train']}"))).transitions()
    fit, _ = stages.split_train_val(train, cfg["config"]["val_fraction"])
    sigma = fit.next_states.std(axis=0)
    probe = sorted(next(cells.glob(f"analysis-probes/{cfg['inputs']['probes']}")).glob("probe-pin*.arrow"))[0]
    ds = load_dataset(probe)
    tr = ds.transitions()
    dims = dynamic_dims(ds.schema)
    z = (model.predict_dataset(tr)[:, dims] - tr.next_states[:, dims]) / (sigma[dims] + 1e-6)
    per = ds.manifest["probe"]["per_cell"]
    np.testing.assert_allclose(maps[0].err, (z ** 2).mean(axis=1).reshape(-1, per).mean(axis=1), rtol=1e-6)


def test_rerun_uses_the_cached_cells(analysed):
    cells = sorted((analysed / "cells").glob("analysis-*/*/done.json"))
    before = {p: p.stat().st_mtime_ns for p in cells}
    assert main(_args(analysed, "--analysis", "error-density")) == 0
    after = sorted((analysed / "cells").glob("analysis-*/*/done.json"))
    assert after == cells and all(p.stat().st_mtime_ns == before[p] for p in after)


def test_analyses_main_runs_on_the_finished_cells_only(analysed):
    from experiments.analyses import main as analyses_main

    n_cells = len(list((analysed / "cells").glob("*/*/done.json")))
    assert analyses_main(["--env", "give_way", "--profile", "tiny", "--profile-file", str(TINY), "--out",
                          str(analysed), "--analysis", "structure"]) == 0
    text = (analysed / "give_way" / "tiny" / "analyses.md").read_text()
    assert "Structure vs error" in text and "Spatial error density" in text      # earlier sections kept
    assert len(list((analysed / "cells").glob("*/*/done.json"))) == n_cells      # no sweep cell was run


def test_interventions_compare_each_zeta_with_uniform_at_the_same_budget(tmp_path):
    """Smoke version of issue 29: a held-ζ regime beside uniform ζ, paired by dataset, with n."""
    from experiments.run import main as run_main

    args = ["--env", "give_way", "--profile", "tiny-active", "--profile-file", str(TINY), "--out", str(tmp_path),
            "--no-progress", "--executor", "serial", "--analysis", "interventions"]
    assert run_main(args) == 0
    d = tmp_path / "give_way" / "tiny-active"
    s = json.loads((d / "interventions.json").read_text())
    assert s["reference"] == "normal" and s["regimes"]["held5"] == {"intervention": "held", "steps": 5}
    assert s["regimes"]["disagree"] == {"intervention": "disagreement", "steps": 0, "rounds": 2, "candidates": 4,
                                        "members": 3, "epochs": 2}
    cost = s["cost"]["disagree"]                                        # targeting's cost beside the sweep's time
    assert cost["datasets"] == 10 and 0 < cost["intervention_seconds"] < cost["sweep_seconds"]
    dv = [r for r in s["table"] if r["quantity"] == "delta_variance"]
    assert {(r["eval_set"], r["model"]) for r in dv} == {(e, m) for e in ("adversarial", "random")
                                                          for m in ("awm", "icwm")}
    assert all(r["n"] == 10 and r["ratio"] > 0 for r in dv)            # 2 σ x 5 replicates, paired
    per = {r["quantity"]: r for r in s["table"] if r["model"] == "-"}
    assert set(per) == {"graph_error", "coverage", "success"} and per["coverage"]["n"] == 10
    assert 0 <= per["success"]["ours"] <= 1
    report = (d / "report.md").read_text()
    assert "Persistent random actions against uniform ζ" in report and "**Reading.**" in report
    assert "Cost of targeting (`disagree`)" in report
    # held ζ is in the dataset's identity; the uniform regime's cells are the plain ones
    rows = pq.read_table(d / "results.parquet").to_pylist()
    assert {r["regime"] for r in rows if r["row_kind"] == "model"} == {"normal", "held5", "disagree"}


def test_the_cli_flags_become_explicit_options_not_globals():
    from experiments.analyses import options
    from icwm_mj.analyses import DEFAULT_OPTIONS, SECTIONS

    assert set(SECTIONS) == set(ANALYSES)                               # every analysis has its report section
    assert options() == DEFAULT_OPTIONS and options(ablation_sigmas=[]) == DEFAULT_OPTIONS
    o = options(ablation_sigmas=[0.5], matrix_sigmas=[], uncertainty_sigmas=[0.99])
    assert (o.ablation_sigmas, o.matrix_sigmas, o.uncertainty_sigmas) == ((0.5,), (), (0.99,))
    assert DEFAULT_OPTIONS.matrix_sigmas == (0.01, 0.5, 0.99) and DEFAULT_OPTIONS.replicates is None


def test_analyses_side_by_side_give_the_rows_of_a_run_one_after_another(analysed, tmp_path):
    """The local pool's two workers run whole analyses in spawned processes; recomputed from
    scratch (the analysis cells removed), rows and sections equal the serial run's."""
    import shutil

    out = tmp_path / "runs"
    shutil.copytree(analysed, out, ignore=shutil.ignore_patterns("analysis-*"))
    assert not list((out / "cells").glob("analysis-*"))
    argv = [a if a != "serial" else "local" for a in _args(out, "--report-only", "--analysis", "all", "--workers", "2")]
    assert main(argv) == 0
    assert main(_args(analysed, "--report-only", "--analysis", "all")) == 0     # the serial rows (cached cells)

    def analysis_rows(root):
        rows = pq.read_table(root / "give_way" / "tiny" / "results.parquet").to_pylist()
        return sorted(json.dumps(r, sort_keys=True, default=str) for r in rows if r["row_kind"].startswith("analysis:"))

    serial, parallel = analysis_rows(analysed), analysis_rows(out)
    assert len(parallel) == len(serial) > 50 and parallel == serial
    sections = [ln for ln in (out / "give_way" / "tiny" / "report.md").read_text().splitlines() if ln.startswith("## ")]
    assert sections == [ln for ln in (analysed / "give_way" / "tiny" / "report.md").read_text().splitlines()
                        if ln.startswith("## ")]
    assert len(list((out / "cells").glob("analysis-*/*/done.json"))) == len(
        list((analysed / "cells").glob("analysis-*/*/done.json")))


def test_analyses_of_a_slice_go_to_its_folder_and_into_the_assembled_report(tmp_path):
    """experiments.analyses --obs cuts the slice as experiments.run did, beside its sweep (a slice
    whose first replicates are done can have its analyses before its last models)."""
    from experiments.analyses import main as analyses_main
    from experiments.assemble import main as assemble

    out = tmp_path / "runs"
    base = ["--env", "give_way", "--profile", "tiny-slices", "--profile-file", str(TINY), "--out", str(out)]
    assert main([*base, "--obs", "full", "--no-progress", "--executor", "serial"]) == 0
    sweep_cells = set((out / "cells").glob("*/*/done.json"))
    assert analyses_main([*base, "--obs", "full", "--analysis", "structure"]) == 0
    folder = out / "give_way" / "tiny-slices" / "slices" / "obs=full"
    assert (folder / "structure.json").exists() and "Structure vs error" in (folder / "structure.md").read_text()
    assert not (out / "give_way" / "tiny-slices" / "structure.json").exists()
    new = set((out / "cells").glob("*/*/done.json")) - sweep_cells
    assert new and all(p.parent.parent.name.startswith("analysis-") for p in new)     # no sweep cell ran
    assert assemble(["--env", "give_way", "--slices", str(folder), "--out", str(tmp_path / "a")]) == 0
    assert "## Slice obs=full: Structure vs error" in (tmp_path / "a" / "report.md").read_text()


def test_the_cloud_inputs_are_prefixes_holding_enough_complete_rows():
    """With an agent hidden at times, the uncertainty cell draws on a contiguous prefix that holds
    ``n`` complete rows (a recurrent spine keeps its history); without, the first ``n`` rows."""
    from icwm_mj.analyses.uncertainty import complete_prefix
    from icwm_mj.data import Transitions
    from icwm_mj.envs.schema import MISSING

    s = np.arange(20.0)[:, None].repeat(2, axis=1)
    s[[0, 1, 2, 5, 6], 1] = MISSING                       # b hidden at t in rows 0-2, 5-6
    s1 = s + 1.0
    s1[[4, 5, 11], 1] = MISSING                           # ... and at t + 1 in rows 4, 5, 11
    data = Transitions(s, np.zeros((20, 1)), s1, np.zeros(20, int), ("a", "b"), ("u",))
    # complete rows: 3, 7, 8, 9, 10, 12, ...: the 4th is row 9
    assert complete_prefix(data, 4).n == 10
    assert complete_prefix(data, 100).n == 20
    full = Transitions(s[:, :1], np.zeros((20, 1)), s1[:, :1], np.zeros(20, int), ("a",), ("u",))
    assert complete_prefix(full, 4).n == 4
