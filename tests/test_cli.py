"""CLIs derived from dataclasses (icwm_mj.cli): flags from fields, presets as defaults, one-line errors."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated

import pytest
import tyro

from icwm_mj.cli import parse


@dataclass(frozen=True)
class _Inner:
    rollout_steps: int = 100      # steps per world


@dataclass(frozen=True)
class _Args:
    env: str
    """env name"""
    sigma: tuple[float, ...] = (0.5,)
    progress: bool = True
    inner: Annotated[_Inner, tyro.conf.OmitArgPrefixes] = field(default_factory=_Inner)


def test_fields_become_flags_and_a_preset_supplies_defaults():
    a = parse(_Args, ["--env", "x", "--sigma", "0.1", "0.9", "--no-progress", "--rollout-steps", "7"], prog="t")
    assert a == _Args("x", (0.1, 0.9), False, _Inner(7))
    b = parse(_Args, [], prog="t", default=_Args("y", inner=_Inner(3)))
    assert b.env == "y" and b.inner.rollout_steps == 3


@pytest.mark.parametrize("argv, flag", [(["--env", "x", "--rollout-steps", "abc"], "--rollout-steps"),
                                        ([], "--env"), (["--env", "x", "--bogus", "1"], "--bogus")])
def test_bad_input_exits_2_with_one_line_naming_the_flag(capsys, argv, flag):
    with pytest.raises(SystemExit) as info:
        parse(_Args, argv, prog="t")
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("t: error: ") and err.count("\n") == 1 and flag in err


def test_every_command_writes_under_git_ignored_folders_by_default():
    """No command changes a tracked file unless a flag asks: each CLI's default output folder is
    git-ignored (committed results are refreshed with an explicit --out results/... or assets/...)."""
    import subprocess
    from pathlib import Path

    from experiments import discovery, world_models
    from icwm_mj.discovery import truth as ground_truth
    from icwm_mj.experts import train
    from tools import layouts, view

    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "rev-parse"], cwd=root, capture_output=True).returncode:
        pytest.skip("not a git checkout")
    from experiments.run import _parser as run_parser
    from icwm_mj.collect.__main__ import CollectArgs

    defaults = {"experiments.run --out": run_parser().get_default("out"),
                "experiments.discovery --out": discovery.OUT, "experiments.world_models --out": world_models.OUT,
                "experts.train --out": train.RUNS, "tools.layouts --out": layouts.DEFAULT_OUT,
                "collect --out": CollectArgs.out, "ground truth cache": ground_truth._cache_path(
                    {"env": "give_way", "obs": "full", "n_agents": 2}).parent,
                "tools.view gallery work": Path("out/view-gallery"), "discovery data": Path("data/discovery")}
    for what, path in defaults.items():
        probe = Path(path) / "probe.file"
        ignored = subprocess.run(["git", "check-ignore", "-q", str(probe)], cwd=root).returncode == 0
        assert ignored, f"{what}: default {path} is not git-ignored"
    assert "out/view-gallery" in Path(view.__file__).read_text()     # the gallery's work folder named above
