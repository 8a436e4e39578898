"""Derived outputs are rebuilt exactly from the physical variables, on the simulators' own states."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.envs.registry import make
from icwm_mj.envs.schema import MISSING
from icwm_mj.models.derived import DerivedOutputs


def steps(env: str, obs: str, n: int = 30) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    sim = make(env, obs=obs, batch=8, seed=5)
    rng = np.random.default_rng(6)
    s, s1 = [], []
    for _ in range(n):
        a = sim.state()
        sim.step(rng.uniform(-1, 1, (sim.B, sim.n_agents, sim.action_dim)))
        s.append(a)
        s1.append(sim.state())
    return np.concatenate(s), np.concatenate(s1), sim.schema.names


@pytest.mark.parametrize("env,obs,rebuilt", [("navigation", "full", 2 * (4 + 12)),
                                              ("navigation", "partial", 2 * (4 + 12)),
                                              ("give_way", "full", 2), ("give_way", "noisy", 2)])
def test_rebuild_from_true_physical_outputs_is_exact(env, obs, rebuilt) -> None:
    s, s1, names = steps(env, obs)
    d = DerivedOutputs(names)
    assert len(d.derived) == rebuilt and all(".lidar" in n or ".goal" in n or n.startswith("rel.")
                                               for n in d.describe()["rebuilt"])
    np.testing.assert_allclose(d.complete(s, s1[:, d.physical]), s1, atol=1e-12)
    if obs == "partial":
        assert np.any(s1 == MISSING)


def test_no_rebuild_keeps_every_output_physical() -> None:
    _, _, names = steps("navigation", "full", 1)
    d = DerivedOutputs(names, rebuild=False)
    assert len(d.derived) == 0 and len(d.physical) == len(names)
