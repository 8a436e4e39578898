"""``make``: the batched simulator of a registered env (the envs register in :mod:`icwm_mj.settings`)."""

from __future__ import annotations

import os
from pathlib import Path

from icwm_mj.envs.core import Sim
from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.layout import Layout
from icwm_mj.settings import check_args, settings_for


def sim_class(env: str) -> type[Sim]:
    """The ``Sim`` subclass of ``env`` (a ValueError names an unknown env)."""
    return check_args(env).sim_class()


def resolve_layout(env: str, layout: Layout | str | os.PathLike | None, n_agents: int | None) -> Layout:
    """The layout to use: the env's default, a :class:`Layout`, or a TOML file path."""
    # any agent count the scene takes (SceneRules.agent_range), not only those with experts
    check_args(env, n_agents=n_agents, any_count=True)
    if layout is None:
        return default_layout(env, n_agents)
    if isinstance(layout, (str, os.PathLike)):
        layout = Layout.load(Path(layout))
    if not isinstance(layout, Layout):
        raise TypeError(f"layout must be a Layout, a TOML path or None, got {type(layout).__name__}")
    if layout.env != env:
        raise ValueError(f"layout.env {layout.env!r} does not match env {env!r}")
    if n_agents is not None and layout.n_agents != n_agents:
        raise ValueError(f"n_agents={n_agents} disagrees with the layout's n_agents={layout.n_agents}")
    return layout


def make(env: str, *, layout: Layout | str | os.PathLike | None = None, obs: str = "full",
         n_agents: int | None = None, batch: int = 1, seed: int = 0) -> Sim:
    """The batched simulator of ``env`` (B = ``batch`` worlds), reset with ``seed``."""
    lay = resolve_layout(env, layout, n_agents)
    return settings_for(env).sim_class()(lay, obs=obs, batch=batch, seed=seed)
