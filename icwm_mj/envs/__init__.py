"""Simulator core: ``make`` the batched MuJoCo simulator, or wrap it for PettingZoo / torchrl / dm_env.

Each env's facts (agent counts, observation modes, presets, ...) are its record in
:mod:`icwm_mj.settings`.

>>> sim = make("navigation", n_agents=2, batch=32, seed=0)
>>> result = sim.step(actions)          # actions (32, 2, 2) in [-1, 1]
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING

from icwm_mj.envs.core import ActionError, PhysicsError, Sim, SimState, StepResult
from icwm_mj.envs.registry import make, resolve_layout, sim_class
from icwm_mj.envs.schema import MISSING, Schema, Var

if TYPE_CHECKING:
    from icwm_mj.envs.dm_env import SimDmEnv
    from icwm_mj.envs.pettingzoo import SimParallelEnv
    from icwm_mj.envs.torchrl import SimTorchRLEnv
    from icwm_mj.scenes.layout import Layout


def pettingzoo_env(env: str, *, layout: Layout | str | os.PathLike | None = None, obs: str = "full",
                   n_agents: int | None = None, batch: int = 1, seed: int = 0) -> SimParallelEnv:
    """A PettingZoo ``ParallelEnv`` of one world (``batch`` must be 1)."""
    from icwm_mj.envs.pettingzoo import SimParallelEnv
    return SimParallelEnv(make(env, layout=layout, obs=obs, n_agents=n_agents, batch=batch, seed=seed))


def torchrl_env(env: str, *, layout: Layout | str | os.PathLike | None = None, obs: str = "full",
                n_agents: int | None = None, batch: int = 1, seed: int = 0) -> SimTorchRLEnv:
    """A torchrl ``EnvBase`` over ``batch`` worlds, group key ``agents``."""
    from icwm_mj.envs.torchrl import SimTorchRLEnv
    return SimTorchRLEnv(make(env, layout=layout, obs=obs, n_agents=n_agents, batch=batch, seed=seed))


def dm_env_env(env: str, *, layout: Layout | str | os.PathLike | None = None, obs: str = "full",
               n_agents: int | None = None, seed: int = 0) -> SimDmEnv:
    """A multi-agent ``dm_env.Environment`` of one world: dict actions / observations / rewards per agent."""
    from icwm_mj.envs.dm_env import SimDmEnv
    return SimDmEnv(make(env, layout=layout, obs=obs, n_agents=n_agents, batch=1, seed=seed))


__all__ = ["make", "pettingzoo_env", "torchrl_env", "dm_env_env", "Sim", "SimState", "StepResult", "ActionError",
           "PhysicsError", "Schema", "Var", "MISSING", "resolve_layout", "sim_class"]
