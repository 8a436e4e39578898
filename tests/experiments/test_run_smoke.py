"""The smoke profile of every env end to end, in the default suite (≈ 20-30 s each on 2 cores)."""

import pyarrow.parquet as pq
import pytest

from experiments.run import main


@pytest.mark.parametrize("env", ["give_way", "navigation", "two_door"])
def test_smoke_profile(env, tmp_path, capsys):
    assert main(["--env", env, "--profile", "smoke", "--out", str(tmp_path), "--workers", "2", "--no-progress"]) == 0
    out = tmp_path / env / "smoke"
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out
    rows = pq.read_table(out / "results.parquet").to_pylist()
    models = {r["model"] for r in rows if r["row_kind"] == "model"}
    assert models == {"awm", "focus", "bcwm", "icwm", "icwm_matrix", "ricwm", "ricwm_matrix", "cvae"}
    assert {r["replicate"] for r in rows if r["row_kind"] == "model"} == {0, 1}
    assert {r["obs"] for r in rows} == {"full", "noisy" if env == "give_way" else "partial"}
    assert {r["mask"] for r in rows if r["row_kind"] == "discovery"} == {"pc", "pcmciplus"}
    assert all(r["persistence"] is not None for r in rows if r["row_kind"] == "model" and r["metric"] == "mse")
    assert (out / "figures" / "fig3b_adversarial.png").exists()
    report = (out / "report.md").read_text()
    assert "Status: **complete**" in report and report.count("Verdict: **") == 3
    assert report.splitlines()[2].startswith("> **Smoke run: not a finding.**")
    # every claim states its unit and n; C4 reads the persistence ratio before any trend
    assert report.count("Unit: one") >= 3 and "MSE / persistence" in report and "n datasets" in report
