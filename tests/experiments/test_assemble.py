"""experiments.assemble: a grid run as slices and assembled equals the grid run whole."""

import json
import re
from pathlib import Path

import pyarrow.parquet as pq
import pytest

from experiments.assemble import main as assemble
from experiments.run import main as run

REPO = Path(__file__).resolve().parents[2]
TINY = REPO / "tests" / "sweep" / "tiny_give_way.toml"


def _run(out, *extra):
    return run(["--env", "give_way", "--profile", "tiny-slices", "--profile-file", str(TINY), "--out", str(out),
                "--no-progress", "--executor", "serial", *extra])


def _rows(path):
    return sorted(json.dumps(r, sort_keys=True, default=str) for r in pq.read_table(path).to_pylist())


@pytest.fixture(scope="module")
def sliced(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    for obs in ("full", "noisy"):
        assert _run(out, "--obs", obs) == 0
    assert _run(out, "--report-only") == 0          # the whole grid, read from the same store
    return out


def test_slices_assemble_to_the_whole_grid(sliced, tmp_path):
    base = sliced / "give_way" / "tiny-slices"
    slices = sorted((base / "slices").iterdir())
    assert [p.name for p in slices] == ["obs=full", "obs=noisy"]
    rec = json.loads((slices[1] / "slice.json").read_text())
    assert rec["blocks"] == [[2, "noisy", "normal"]] and rec["grid"] == [[2, "full", "normal"], [2, "noisy", "normal"]]
    assert rec["done"] == rec["cells"] > 0
    assert rec["run_commits"] and set(rec["run_commits"]) == {rec["commit"]}     # every invocation's commit
    assert f"at `{rec['commit']}`" in (slices[1] / "report.md").read_text()
    assert assemble(["--env", "give_way", "--slices", *map(str, slices), "--out", str(tmp_path / "a")]) == 0
    whole, parts = _rows(base / "results.parquet"), _rows(tmp_path / "a" / "results.parquet")
    assert len(parts) == len(whole) > 100 and parts == whole
    report = (tmp_path / "a" / "report.md").read_text()
    assert "the whole grid" in report and "every slice ran at commit" in report
    links = re.findall(r"\[report\]\(([^)]+)\)", report)
    assert len(links) == 2 and all((tmp_path / "a" / link).is_file() for link in links)
    assert any((tmp_path / "a" / "figures").glob("*.png"))


def test_a_slices_analysis_figures_are_linked_from_the_assembled_report(sliced, tmp_path):
    import shutil

    slices = []
    for src in sorted((sliced / "give_way" / "tiny-slices" / "slices").iterdir()):
        slices.append(shutil.copytree(src, tmp_path / "slices" / src.name))
    (slices[0] / "mask-ablation.md").write_text("## Causal-mask ablation\n\n![m](figures/mask-ablation.png)\n")
    (slices[0] / "figures" / "mask-ablation.png").write_bytes(b"png")
    assert assemble(["--env", "give_way", "--slices", *map(str, slices), "--out", str(tmp_path / "a")]) == 0
    report = (tmp_path / "a" / "report.md").read_text()
    images = re.findall(r"!\[[^]]*\]\(([^)]+)\)", report)
    assert "../slices/obs=full/figures/mask-ablation.png" in images
    assert len(images) > 1 and all((tmp_path / "a" / link).is_file() for link in images)


def test_a_slice_resumed_at_another_commit_says_so(sliced, tmp_path):
    import shutil

    slices = sorted((sliced / "give_way" / "tiny-slices" / "slices").iterdir())
    copy = tmp_path / "slices" / slices[0].name
    shutil.copytree(slices[0], copy)
    rec = json.loads((copy / "slice.json").read_text())
    rec["run_commits"] = ["unrecorded", rec["commit"]]              # a first run logged before commits were
    (copy / "slice.json").write_text(json.dumps(rec))
    assert assemble(["--env", "give_way", "--slices", str(copy), "--out", str(tmp_path / "a")]) == 0
    report = (tmp_path / "a" / "report.md").read_text()
    assert "**Code: the slices ran at 2 different commits**" in report
    assert f"| `unrecorded`, `{rec['commit']}` |" in report


def test_a_partial_assembly_names_what_is_missing_and_bad_slices_are_refused(sliced, tmp_path, capsys):
    slices = sorted((sliced / "give_way" / "tiny-slices" / "slices").iterdir())
    assert assemble(["--env", "give_way", "--slices", str(slices[0]), "--out", str(tmp_path / "one")]) == 0
    report = (tmp_path / "one" / "report.md").read_text()
    assert "**missing: 2 agents/noisy/normal**" in report
    assert "Not estimated: profile: preset 'tiny-slices' not in" in report      # the default profile file lacks it
    assert assemble(["--env", "give_way", "--slices", str(slices[0]), "--out", str(tmp_path / "one"),
                     "--profile-file", str(TINY)]) == 0
    cost = (tmp_path / "one" / "report.md").read_text().split("## Blocks not run: their cost")[1].split("\n## ")[0]
    stages = re.findall(r"^\| 2/noisy/normal \| (\w+)( \*)? \| (\d+) \| ([\d.e-]+) \| ([\d.]+) \|$", cost, re.M)
    counts = {st: int(n) for st, _, n, _, _ in stages}
    # the noisy block's own cells (its truth and evaluation sets are not the full block's), each priced
    # at a rate the full slice measured (no '*'), at a positive cost per cell
    assert set(counts) == {"dataset", "truth", "discovery", "score", "baseline", "model", "evaluate"}
    assert counts["model"] == counts["evaluate"] == 4 and counts["dataset"] == 4
    assert all(not star and float(per) > 0 for _, star, _, per, _ in stages)
    assert "--obs noisy --regime normal --budget-minutes 140` (rerun until it exits 0)" in cost
    capsys.readouterr()
    for argv, message in (([str(slices[0]), str(slices[0])], "is in both"),
                          ([str(tmp_path)], "is not a slice folder"),
                          ([str(slices[0])], "not 'navigation'")):
        env = "navigation" if message.startswith("not") else "give_way"
        assert assemble(["--env", env, "--slices", *argv, "--out", str(tmp_path / "x")]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "x").exists()


def test_an_unfinished_slice_is_named(tmp_path):
    """A slice cut by --budget-minutes (its model cells priced at a day per unit) assembles, and
    the report says how many of its cells it holds."""
    rates = tmp_path / "rates"
    rates.mkdir()
    (rates / "rates.json").write_text(json.dumps(
        {"rates": {f"model:{m}": {"seconds": 86400.0, "units": 1.0} for m in ("awm", "icwm")}}))
    out = tmp_path / "runs"
    assert _run(out, "--obs", "full", "--budget-minutes", "10", "--rates-from", str(rates)) == 3
    folder = out / "give_way" / "tiny-slices" / "slices" / "obs=full"
    rec = json.loads((folder / "slice.json").read_text())
    assert 0 < rec["done"] < rec["cells"]
    assert assemble(["--env", "give_way", "--slices", str(folder), "--out", str(tmp_path / "a")]) == 0
    report = (tmp_path / "a" / "report.md").read_text()
    assert f"**Unfinished: slice obs=full holds {rec['done']} of its {rec['cells']} cells**" in report


def test_a_block_cut_by_replicate_assembles_to_the_whole_block(tmp_path, capsys):
    """``--replicate 0`` and ``--replicate 1`` slices of one block assemble to the block run whole;
    one alone names the replicate missing, prices it and gives its command; overlaps are refused."""
    out = tmp_path / "runs"

    def run_r(*extra):
        return run(["--env", "give_way", "--profile", "tiny-replicates", "--profile-file", str(TINY),
                    "--out", str(out), "--no-progress", "--executor", "serial", *extra])

    for r in ("0", "1"):
        assert run_r("--obs", "full", "--replicate", r) == 0
    assert run_r("--obs", "full") == 0                      # the whole block, every cell cached
    base = out / "give_way" / "tiny-replicates" / "slices"
    r0, r1, whole = base / "obs=full,replicate=0", base / "obs=full,replicate=1", base / "obs=full"
    rec = json.loads((r1 / "slice.json").read_text())
    assert rec["replicates"] == [1] and rec["grid_replicates"] == 2 and rec["done"] == rec["cells"]
    assert "Replicates: 1 independent training datasets per (obs, regime, σ) (replicates 1 of 2)" in \
        (r1 / "report.md").read_text()
    assert assemble(["--env", "give_way", "--slices", str(r0), str(r1), "--out", str(tmp_path / "a")]) == 0
    parts, full = _rows(tmp_path / "a" / "results.parquet"), _rows(whole / "results.parquet")
    assert len(parts) == len(full) > 50 and parts == full
    report = (tmp_path / "a" / "report.md").read_text()
    assert "the whole grid" in report and "| obs=full,replicate=1 | 2/full/normal (replicate 1) |" in report
    assert assemble(["--env", "give_way", "--slices", str(r0), "--out", str(tmp_path / "b"),
                     "--profile-file", str(TINY)]) == 0
    report = (tmp_path / "b" / "report.md").read_text()
    assert "**missing: 2 agents/full/normal (replicate 1)**" in report
    cost = report.split("## Blocks not run: their cost")[1].split("\n## ")[0]
    row = r"^\| 2/full/normal \(replicate 1\) \| ([a-z]+) \| (\d+) \|"
    counts = {st: int(n) for st, n in re.findall(row, cost, re.M)}
    # replicate 1's own cells only: the truth and evaluation sets are replicate 0's slice's too
    assert counts == {"dataset": 2, "discovery": 2, "score": 2, "baseline": 2, "model": 4, "evaluate": 4}
    assert "--obs full --regime normal --replicate 1 --budget-minutes 140`" in cost
    capsys.readouterr()
    assert assemble(["--env", "give_way", "--slices", str(r0), str(whole), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip()
    assert "block agents=2 obs=full regime=normal (replicate 0) is in both" in err and "\n" not in err
