"""The one place envs register themselves, and ``make``."""

from __future__ import annotations

import os
from pathlib import Path

from icwm_mj.envs.core import Sim
from icwm_mj.envs.give_way import GiveWay
from icwm_mj.envs.navigation import Navigation
from icwm_mj.envs.two_door import TwoDoor
from icwm_mj.scenes.defaults import default_layout
from icwm_mj.scenes.layout import ENV_AGENTS, Layout

ENVS: dict[str, type[Sim]] = {"navigation": Navigation, "give_way": GiveWay, "two_door": TwoDoor}
AGENT_COUNTS: dict[str, tuple[int, ...]] = {"navigation": (2, 3, 4), "give_way": (2,), "two_door": (2,)}


def resolve_layout(env: str, layout: Layout | str | os.PathLike | None, n_agents: int | None) -> Layout:
    """The layout to use: the env's default, a :class:`Layout`, or a TOML file path."""
    if env not in ENVS:
        raise ValueError(f"env {env!r}: unknown (known: {', '.join(sorted(ENVS))})")
    lo, hi = ENV_AGENTS[env]          # the layout validator's limits (AGENT_COUNTS: those with experts)
    if n_agents is not None and (isinstance(n_agents, bool) or not isinstance(n_agents, int)
                                 or not lo <= n_agents <= hi):
        raise ValueError(f"n_agents={n_agents!r}: env {env!r} supports {lo} to {hi} agents")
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
    return ENVS[env](lay, obs=obs, batch=batch, seed=seed)
