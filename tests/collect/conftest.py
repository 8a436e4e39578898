"""Shared fixtures of the collection tests: a small deterministic expert of our own."""

from __future__ import annotations

import numpy as np
import pytest

from icwm_mj.envs.core import Sim


class GoToGoal:
    """Proportional go-to-goal rule (navigation/give_way): u = clip(gain * (goal - pos)).

    Deterministic and independent of the experts package, so these tests pin the collector only.
    """

    def __init__(self, env: str, gain: float = 2.0):
        self.env = env
        self.gain = gain
        self.id = f"test/go-to-goal/{env}"

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        if sim.name == "two_door":      # drive forward, turn slowly, never interact
            u = np.zeros((sim.B, sim.n_agents, 3))
            u[..., 0], u[..., 1] = 0.5, 0.2
            return u
        return np.clip(self.gain * (sim.goals() - sim.positions()), -1.0, 1.0)


@pytest.fixture(scope="session")
def expert():
    return GoToGoal
