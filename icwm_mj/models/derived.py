"""Derived outputs: state columns that are exact functions of other columns, rebuilt, not learned.

Some state variables carry no dynamics of their own; they are computed from the physical variables
(positions) by a known formula. Learning them wastes capacity and lets them swamp the loss (98% of
navigation's lidar readings are 0.35, so a hit is a -12σ target), and asking a model to predict
them independently makes its prediction inconsistent with its own positions. So a world model
predicts only the *physical* outputs and rebuilds the derived ones from its predicted positions:

============================  ===========================================================  ============
variable (by name)            rebuilt as                                                   env
============================  ===========================================================  ============
``rel.dx``, ``rel.dy``        ``|x0' - x1'|``, ``|y0' - y1'|`` (from the predicted positions)   give_way
``agent{i}.goal{j}.dx/.dy``   ``offset_t + (p̂_i' - p_i)`` (goals do not move; MISSING stays)  navigation
``agent{i}.lidar{kk}``        the env's lidar (``icwm_mj.envs.sensors.lidar``) at p̂'           navigation
============================  ===========================================================  ============

Everything else (positions, velocities, headings, door states, controller state) is physical and
predicted. Recognition is by variable name, so a :class:`Transitions` needs no env metadata; the
lidar geometry (agent radius, range) defaults to navigation's and is part of the spec.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from icwm_mj.envs.navigation import LIDAR_RANGE as NAVIGATION_LIDAR_RANGE
from icwm_mj.envs.schema import MISSING
from icwm_mj.envs.sensors import lidar, ray_directions
from icwm_mj.scenes.defaults import default_layout

NAVIGATION_AGENT_RADIUS = default_layout("navigation").agent_radius

_REL = re.compile(r"^rel\.d([xy])$")
_GOAL = re.compile(r"^agent(\d+)\.goal(\d+)\.d([xy])$")
_LIDAR = re.compile(r"^agent(\d+)\.lidar(\d+)$")


@dataclass(frozen=True)
class DerivedOutputs:
    """Which outputs of ``state_names`` are rebuilt, and how (see the module docstring).

    Attributes:
        state_names: the state variables, in column order.
        agent_radius, lidar_range: lidar geometry (navigation's by default).
        rebuild: False = every output is physical (the paper: the network predicts all of s').
    """

    state_names: tuple[str, ...]
    agent_radius: float = NAVIGATION_AGENT_RADIUS
    lidar_range: float = NAVIGATION_LIDAR_RANGE
    rebuild: bool = True
    _rel: dict[int, tuple[int, int]] = field(default_factory=dict, init=False, repr=False, compare=False)
    _goal: dict[int, tuple[int, int]] = field(default_factory=dict, init=False, repr=False, compare=False)
    _lidar: dict[int, list[tuple[int, int]]] = field(default_factory=dict, init=False, repr=False, compare=False)
    _pos: dict[int, tuple[int, int]] = field(default_factory=dict, init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        names = tuple(self.state_names)
        object.__setattr__(self, "state_names", names)
        idx = {n: k for k, n in enumerate(names)}
        pos = {}
        for name, k in idx.items():
            m = re.match(r"^agent(\d+)\.x$", name)
            if m and f"agent{m.group(1)}.y" in idx:
                pos[int(m.group(1))] = (k, idx[f"agent{m.group(1)}.y"])
        if not self.rebuild:
            return
        for name, k in idx.items():
            if (m := _REL.match(name)) and {0, 1} <= set(pos):
                axis = "xy".index(m.group(1))
                self._rel[k] = (pos[0][axis], pos[1][axis])
            elif (m := _GOAL.match(name)) and int(m.group(1)) in pos:
                self._goal[k] = (pos[int(m.group(1))]["xy".index(m.group(3))], 0)
            elif (m := _LIDAR.match(name)) and int(m.group(1)) in pos:
                self._lidar.setdefault(int(m.group(1)), []).append((int(m.group(2)), k))
        # lidar needs every agent's position; otherwise leave the rays physical
        if self._lidar and not set(self._lidar) <= set(pos):
            self._lidar.clear()
        self._pos.update(pos)

    # ---- which columns ------------------------------------------------------------------------
    @property
    def derived(self) -> np.ndarray:
        """Indices of the rebuilt outputs (sorted)."""
        ks = list(self._rel) + list(self._goal) + [k for rays in self._lidar.values() for _, k in rays]
        return np.array(sorted(ks), dtype=np.int64)

    @property
    def physical(self) -> np.ndarray:
        """Indices of the predicted outputs (sorted): all columns not rebuilt."""
        return np.setdiff1d(np.arange(len(self.state_names)), self.derived).astype(np.int64)

    @property
    def physical_names(self) -> tuple[str, ...]:
        return tuple(self.state_names[k] for k in self.physical)

    def describe(self) -> dict[str, list[str]]:
        """``{"rebuilt": [...], "predicted": [...]}`` variable names."""
        return {"rebuilt": [self.state_names[k] for k in self.derived], "predicted": list(self.physical_names)}

    # ---- rebuilding ---------------------------------------------------------------------------
    def complete(self, states: np.ndarray, physical_next: np.ndarray) -> np.ndarray:
        """Full next states ``(n, d_s)`` from states ``(n, d_s)`` and predicted physical outputs ``(n, P)``."""
        states = np.asarray(states, dtype=np.float64)
        out = states.copy()
        out[:, self.physical] = physical_next
        for k, (a, b) in self._rel.items():
            out[:, k] = np.abs(out[:, a] - out[:, b])
        for k, (p, _) in self._goal.items():
            shifted = states[:, k] + (out[:, p] - states[:, p])
            out[:, k] = np.where(states[:, k] == MISSING, MISSING, shifted)
        if self._lidar:
            agents = sorted(self._pos)
            positions = np.stack([out[:, list(self._pos[i])] for i in agents], axis=1)   # (n, agents, 2)
            n_rays = max(r for rays in self._lidar.values() for r, _ in rays) + 1
            rays = lidar(positions, self.agent_radius, ray_directions(n_rays), self.lidar_range)
            for a, cols in self._lidar.items():
                for r, k in cols:
                    out[:, k] = rays[:, agents.index(a), r]
        return out

    def to_dict(self) -> dict:
        return {"agent_radius": self.agent_radius, "lidar_range": self.lidar_range, "rebuild": self.rebuild}
