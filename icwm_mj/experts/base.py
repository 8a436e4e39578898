"""The expert interface every policy implements (scripted or MAPPO), and the registry that
collection and evaluation load experts from.

An expert is deterministic: ``act`` returns pi_exp, the policy's mean action (MAPPO) or its
scripted rule. The sigma-mixture in ``icwm_mj.collect`` wraps it with uniform random actions.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from icwm_mj.envs.core import Sim


@runtime_checkable
class Expert(Protocol):
    """A deterministic multi-agent policy for one env.

    Attributes:
        id: a stable identifier written into dataset manifests (e.g. ``scripted/navigation``,
            ``mappo/navigation-n2-full@<sha256[:12]>``).
        env: the env name it was made for.
    """

    id: str
    env: str

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        """Actions (B, n_agents, action_dim) in [-1, 1] for policy inputs ``obs`` (B, n_agents, obs_dim).

        ``sim`` is the simulator the observations came from (scripted experts read its
        geometry; learned experts use ``obs`` only).
        """
        ...
