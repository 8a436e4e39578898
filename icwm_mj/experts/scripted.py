"""Scripted (greedy) experts: the fallback policies and the baseline MAPPO must match.

They are privileged controllers: they read the simulator's true positions, velocities and goals
(``sim.positions()`` etc.), not the possibly masked or noisy observation, so the same rule serves
every observation mode. Every rule is deterministic and vectorised over the B worlds.

- navigation: a dead-beat velocity law inverting the env's dynamics (drag 0.25 once per step,
  then ``v += 0.1 u``; free terminal speed ``0.4 |u|``), a proportional desired velocity toward
  the own goal, and a repulsive-plus-tangential velocity from nearby agents.
- give_way: a yield rule on VMAS velocity-controller semantics (``u = v_des / 0.5``): agent 1
  backs into the bay, agent 0 waits short of it until the bay is occupied, passes, then agent 1
  leaves the bay for its goal.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icwm_mj.envs.core import Sim
from icwm_mj.envs.give_way import V_MAX as GW_V_MAX
from icwm_mj.envs.navigation import DRAG

NAV_SUBSTEP_GAIN = 0.1     # velocity change per unit force per control step (2 substeps x 0.05 s, mass 1)
NAV_MAX_SPEED = 0.4        # terminal speed under |u| = 1: v = (1 - DRAG) v + 0.1 u  ->  v = 0.4 u


def _clip_norm(v: np.ndarray, limit: float) -> np.ndarray:
    """Scale rows of ``v`` (..., 2) down to norm ``limit``."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return np.where(n > limit, v * limit / np.maximum(n, 1e-12), v)


@dataclass(frozen=True)
class NavigationScripted:
    """Greedy navigation with pairwise avoidance.

    Attributes:
        gain: desired speed per metre of goal distance (1/s).
        avoid_radius: centre distance below which two agents push each other apart (m).
        avoid_gain: peak repulsive speed at contact (m/s).
        swirl: tangential share of the avoidance velocity (breaks head-on deadlocks; all agents
            turn the same way, so two agents pass each other on the right).
    """

    gain: float = 3.0
    avoid_radius: float = 0.32
    avoid_gain: float = 0.4
    swirl: float = 1.0
    env: str = "navigation"

    @property
    def id(self) -> str:
        return "scripted/navigation"

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        """Actions (B, n, 2) from the true positions, velocities and goals of ``sim``."""
        pos, vel, goal = sim.positions(), sim.velocities(), sim.goals()
        to_goal = goal - pos
        dist = np.linalg.norm(to_goal, axis=-1, keepdims=True)
        v_des = _clip_norm(self.gain * to_goal, NAV_MAX_SPEED)
        rel = pos[:, :, None, :] - pos[:, None, :, :]                     # (B, i, j, 2): p_i - p_j
        d = np.linalg.norm(rel, axis=-1, keepdims=True)
        n = sim.n_agents
        near = (d < self.avoid_radius) & ~np.eye(n, dtype=bool)[None, :, :, None]
        unit = rel / np.maximum(d, 1e-9)
        tangent = np.stack([unit[..., 1], -unit[..., 0]], axis=-1)        # rotate -90 deg
        # Only swirl around agents that lie ahead (toward the own goal); push otherwise.
        ahead = (np.einsum("bijc,bic->bij", -unit, to_goal / np.maximum(dist, 1e-9)) > 0)[..., None]
        strength = np.where(near, (self.avoid_radius - d) / (self.avoid_radius - 2 * sim.layout.agent_radius), 0.0)
        strength = np.clip(strength, 0.0, 1.0)
        push = (unit + self.swirl * ahead * tangent) * strength
        # an agent sitting on its goal only yields weakly so it does not drift off for long
        settled = (dist < 0.05)[:, :, None, :]
        push = np.where(settled, 0.5 * push, push)
        v_des = _clip_norm(v_des + self.avoid_gain * push.sum(axis=2), NAV_MAX_SPEED)
        u = (v_des - (1.0 - DRAG) * vel) / NAV_SUBSTEP_GAIN
        return _clip_norm(u, 1.0)


@dataclass(frozen=True)
class GiveWayScripted:
    """Agent 1 yields into the bay, agent 0 passes, then agent 1 goes.

    Attributes:
        gain: desired speed per metre to the current waypoint (1/s), clipped to 0.5 m/s.
        bay_y: depth of the yielding agent's waypoint inside the bay (centre y, bay side up).
        clear_y: bay depth the yielder must reach before the passer crosses the bay.
        wait_x: distance from the bay centre where the passer waits for the bay to be occupied.
        pass_x: how far past the bay the passer must be before the yielder leaves it.
        align: |x| tolerance at which the yielder turns from the corridor into the bay.
    """

    gain: float = 4.0
    bay_y: float = 0.45
    clear_y: float = 0.34
    wait_x: float = 0.45
    pass_x: float = 0.40
    align: float = 0.02
    env: str = "give_way"

    @property
    def id(self) -> str:
        return "scripted/give_way"

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        """Actions (B, 2, 2) = desired velocity / 0.5 from the true positions of ``sim``."""
        pos, goal = sim.positions(), sim.goals()
        side = 1.0 if sim.layout.rooms[1].lo[1] > 0 else -1.0     # bay above (+1) or below (-1)
        bay_x = 0.5 * (sim.layout.rooms[1].lo[0] + sim.layout.rooms[1].hi[0])
        x0, x1, y1 = pos[:, 0, 0], pos[:, 1, 0], side * pos[:, 1, 1]
        heading0 = np.sign(goal[:, 0, 0] - x0)               # +1: agent 0 drives east
        in_bay = y1 > self.clear_y
        passed = heading0 * (x0 - bay_x) > self.pass_x
        # agent 1: to the bay mouth, up into the bay, wait there until agent 0 has passed, then goal
        aligned = np.abs(x1 - bay_x) < self.align
        up = aligned | (y1 > 0.06)
        w1 = np.where(up[:, None], np.stack([np.full_like(x1, bay_x), np.full_like(x1, side * self.bay_y)], -1),
                      np.stack([np.full_like(x1, bay_x), np.zeros_like(x1)], -1))
        leaving = passed & (y1 > 0.0)
        w1 = np.where(leaving[:, None], np.stack([np.full_like(x1, bay_x), np.zeros_like(x1)], -1), w1)
        out = passed & (y1 < 0.06)
        w1 = np.where(out[:, None], goal[:, 1], w1)
        # agent 0: to its goal, but hold short of the bay until agent 1 is inside it
        hold = ~in_bay & ~passed
        w0 = np.where(hold[:, None], np.stack([bay_x - heading0 * self.wait_x, np.zeros_like(x0)], -1), goal[:, 0])
        way = np.stack([w0, w1], axis=1)
        v_des = _clip_norm(self.gain * (way - pos), GW_V_MAX)
        return v_des / GW_V_MAX


SCRIPTED: dict[str, type] = {"navigation": NavigationScripted, "give_way": GiveWayScripted}
