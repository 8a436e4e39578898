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
