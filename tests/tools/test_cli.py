"""Every CLI validates its arguments first and exits 2 with a message, never a traceback, and
writes nothing for a refused command."""

from __future__ import annotations

import pytest

from icwm_mj.collect.__main__ import main as collect_main
from icwm_mj.experts.evaluate import main as evaluate_main


@pytest.mark.parametrize("argv", [["--sigma", "1.5"], ["--sigma", "nan"], ["--sigma", "-0.1"], ["--seed", "-1"],
                                  ["--agents", "9"], ["--obs", "partial"], ["--seed", "x"], ["--profile", "big"],
                                  ["--env", "soccer"]])
def test_collect_refuses_bad_arguments_before_writing(tmp_path, capsys, argv):
    with pytest.raises(SystemExit) as exit_:
        collect_main(["--env", "give_way", "--what", "train", "--out", str(tmp_path / "c"), *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err
    assert not (tmp_path / "c").exists()                 # no run.json before the arguments are checked


@pytest.mark.parametrize("argv", [["--episodes", "0"], ["--episodes", "-5"], ["--seed", "-1"],
                                  ["--agents", "5"], ["--obs", "partial"]])
def test_evaluate_refuses_bad_arguments(capsys, argv):
    env = ["--env", "navigation"] if "--agents" in argv else ["--env", "give_way"]
    with pytest.raises(SystemExit) as exit_:
        evaluate_main([*env, *argv])
    assert exit_.value.code == 2
    err = capsys.readouterr().err
    assert "error:" in err and "Traceback" not in err
