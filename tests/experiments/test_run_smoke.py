"""The smoke profile of every env end to end, in the default suite (≈ 20-30 s each on 2 cores)."""

import pyarrow.parquet as pq
import pytest

from experiments.run import main

RUNS: dict = {}


@pytest.fixture(scope="module")
def smoke_out(tmp_path_factory):
    """The smoke sweep's --out folder (one sweep per env for the module)."""
    return tmp_path_factory.mktemp("smoke")


@pytest.mark.parametrize("env", ["give_way", "navigation", "two_door"])
def test_smoke_profile(env, smoke_out, capsys):
    tmp_path = smoke_out
    assert main(["--env", env, "--profile", "smoke", "--out", str(tmp_path), "--workers", "2", "--no-progress"]) == 0
    RUNS[env] = tmp_path
    out = tmp_path / env / "smoke"
    assert f"report: {out / 'report.md'}" in capsys.readouterr().out
    rows = pq.read_table(out / "results.parquet").to_pylist()
    models = {r["model"] for r in rows if r["row_kind"] == "model"}
    assert models == {"awm", "focus", "bcwm", "icwm", "icwm_matrix", "ricwm", "ricwm_matrix", "cvae"}
    assert {r["replicate"] for r in rows if r["row_kind"] == "model"} == {0, 1}
    assert {r["obs"] for r in rows} == {"full", "noisy" if env == "give_way" else "partial"}
    assert {r["mask"] for r in rows if r["row_kind"] == "discovery"} == {"pc", "pcmciplus"}
    assert all(r["persistence"] is not None for r in rows if r["row_kind"] == "model" and r["metric"] == "mse")
    if env == "two_door":      # MISSING (agent 1 out of view) is neither scored nor learned: partial ≈ full
        import numpy as np

        mse = [r for r in rows if r["row_kind"] == "model" and r["metric"] == "mse"]
        for col in ("value", "persistence", "linear"):
            full, part = (np.median([r[col] for r in mse if r["obs"] == o]) for o in ("full", "partial"))
            assert 0.1 < part / full < 10, (col, full, part)       # was 1e3-1e5 with the -99 counted
    assert (out / "figures" / "fig3b_adversarial.png").exists()
    report = (out / "report.md").read_text()
    assert "Status: **complete**" in report and report.count("Verdict: **") == 3
    assert report.splitlines()[2].startswith("> **Smoke run: not a finding.**")
    # every claim states its unit and n; C4 reads the persistence ratio before any trend
    assert report.count("Unit: one") >= 3 and "MSE / persistence" in report and "n datasets" in report


def test_the_readme_lookups_resolve_after_the_smoke_run(smoke_out, capsys):
    """Every `--where` / `--ls` command the README shows finds cells of `make demo`'s sweep, and the
    artifacts the README opens in them ($DATA/data.arrow, $MODEL/model) exist."""
    import re
    import shlex
    from pathlib import Path

    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    commands = re.findall(r"python -m experiments\.run (--env give_way --profile smoke [^\n)]*--(?:where|ls)[^\n)]*)",
                          readme)
    assert len(commands) >= 4
    tmp_path = smoke_out
    if "give_way" not in RUNS:          # run alone (-k): make the sweep here
        assert main(["--env", "give_way", "--profile", "smoke", "--out", str(tmp_path), "--no-progress"]) == 0
    capsys.readouterr()
    opened = dict(re.findall(r"\$(DATA|MODEL)/([\w.]+)", readme))
    for cmd in commands:
        args = shlex.split(cmd.split("#")[0])
        assert main([*args, "--out", str(tmp_path)]) == 0, cmd
        out = capsys.readouterr().out.split()
        if "--ls" in args:
            assert out[0] == "stage" and any(p.startswith(str(tmp_path)) for p in out), cmd
            continue
        assert len(out) == 1 and Path(out[0]).is_dir(), (cmd, out)
        var = "MODEL" if "stage=model" in args else "DATA"
        assert (Path(out[0]) / opened[var]).exists(), (cmd, opened[var])
