"""The PettingZoo adapter refuses what PettingZoo's own envs refuse: a missing or unknown agent
key, a wrong action shape, and stepping after the episode ended."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.envs import pettingzoo_env


def _zero(env):
    return {a: np.zeros(env.action_space(a).shape, np.float32) for a in env.agents}


def test_missing_and_misspelled_agents_are_errors():
    env = pettingzoo_env("navigation", seed=0)
    env.reset(seed=0)
    acts = _zero(env)
    acts.pop("agent_1")
    with pytest.raises(KeyError, match="agent_1"):
        env.step(acts)
    acts["agnet_1"] = np.zeros(2, np.float32)
    with pytest.raises(KeyError, match="agnet_1"):
        env.step(acts)
    with pytest.raises(ValueError, match="agent_0"):
        env.step({**_zero(env), "agent_0": np.zeros(3)})
    env.step(_zero(env))                                 # the right keys still step


def test_stepping_after_truncation_is_an_error():
    env = pettingzoo_env("give_way", seed=0)
    env.reset(seed=0)
    for _ in range(500):
        *_, trunc, _ = env.step(_zero(env))
    assert all(trunc.values()) and env.agents == [] and env.sim.t[0] == 500
    with pytest.raises(RuntimeError, match="reset"):
        env.step({})
    env.reset(seed=1)
    env.step(_zero(env))
    assert env.sim.t[0] == 1


@pytest.mark.parametrize("missing", ["pettingzoo", "gymnasium"])
def test_a_plain_install_names_the_extra(monkeypatch, missing):
    """Without PettingZoo or gymnasium (a plain install) the adapter says which extra to install."""
    import importlib
    import sys

    monkeypatch.setitem(sys.modules, missing, None)      # makes `import missing` raise ImportError
    monkeypatch.delitem(sys.modules, "icwm_mj.envs.pettingzoo", raising=False)
    with pytest.raises(ImportError, match=r"icwm-mj\[pettingzoo\]") as info:
        importlib.import_module("icwm_mj.envs.pettingzoo")
    assert missing in str(info.value)
    with pytest.raises(ImportError, match=r"icwm-mj\[pettingzoo\]"):
        pettingzoo_env("navigation")
