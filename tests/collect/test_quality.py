"""The quality table and the CLI end to end (smoke sizes)."""

from __future__ import annotations

import json

import numpy as np

from icwm_mj.collect.__main__ import main
from icwm_mj.collect.datasets import CollectSpec, collect
from icwm_mj.collect.quality import quality_row, quality_table, to_markdown
from icwm_mj.collect.storage import load_dataset


def test_quality_row_numbers(expert):
    ds = collect(CollectSpec("give_way", "train", sigma=0.5, transitions=1_100, batch=2), expert("give_way"),
                 progress=False)
    row = quality_row(ds)
    assert row["episodes"] == 3 and row["transitions"] == 1_100
    assert row["length_mean"] == np.mean([500, 500, 100]) and row["length_std"] == np.std([500, 500, 100])
    per_ep = [ds.episode(e)["rewards"].mean() for e in range(3)]
    assert row["reward_mean"] == np.mean(per_ep)
    md = to_markdown(quality_table([ds]))
    assert "| give_way | train | 0.50 |" in md and "366.7±188.6" in md


def test_cli_smoke_run_writes_datasets_table_and_resumes(tmp_path, capsys):
    argv = ["--env", "give_way", "--profile", "smoke", "--obs", "full", "noisy", "--sigma", "0.5",
            "--what", "train", "eval", "--out", str(tmp_path), "--no-progress", "--expert", "scripted"]
    assert main(argv) == 0
    root = tmp_path / "give_way" / "smoke" / "seed0"
    out = capsys.readouterr().out
    assert "| give_way | train | 0.50 |" in out and "| give_way | adversarial | 0.00 |" in out
    run = json.loads((root / "run.json").read_text())
    assert run["profile"] == "smoke" and run["sigma"] == [0.5]
    assert run["obs"] == ["full", "noisy"] and run["progress"] is False and run["expert"] == "scripted"
    ds = load_dataset(root / "noisy" / "train-sigma0.50.arrow")
    assert ds.n_transitions == 2_000 and ds.manifest["obs_mode"] == "noisy"
    assert load_dataset(root / "full" / "adversarial.arrow").n_episodes == 4
    stamp = (root / "full" / "train-sigma0.50.arrow").stat().st_mtime_ns
    assert main(argv) == 0                                    # resume: nothing is collected again
    assert (root / "full" / "train-sigma0.50.arrow").stat().st_mtime_ns == stamp
    assert (root / "quality.csv").read_text().count("\n") == 1 + 2 * 4
