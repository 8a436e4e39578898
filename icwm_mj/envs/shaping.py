"""Potential-based training reward shaping, beside the envs it shapes (MAPPO training reads it).

Training adds ``F = g * phi(s') - phi(s)`` (to every agent) to the env's own reward; each env's
default is its record's ``EnvSettings.shaping`` (:mod:`icwm_mj.settings`), and the geometry comes
from the env's layout and constants (:func:`icwm_mj.envs.give_way.bay_frame`,
:data:`icwm_mj.envs.two_door.STAND_OFF`), the same the scripted experts steer by.

- ``doors`` (two_door, whose own reward is sparse): ``phi = red_open + 1 - d / 3``, ``d`` the
  distance of the nearer agent to the interaction point of the next door (red while red is
  closed, then blue), phi in [0, 2], ``g = gamma``. phi of a terminal state is not zeroed (the
  shaped return then favours ending in high-potential states, i.e. success).
- ``bay`` (give_way): ``phi = d1 - D1`` with ``d1`` agent 1's straight distance to its goal and
  ``D1`` its distance via the bay (``|p1 - bay| + |bay - g1|``) until agent 0 has passed the bay,
  ``d1`` afterwards (so phi = 0 then); ``g = 1``, the same undiscounted difference form as the
  env's own goal-distance reward, which it turns into progress along the yield route.
- ``none``: navigation (its reward is already a dense goal-distance difference).
"""

from __future__ import annotations

import numpy as np

from icwm_mj.envs.give_way import BAY_DEPTH, bay_frame
from icwm_mj.envs.two_door import STAND_OFF


def give_way_potential(sim) -> np.ndarray:
    """(B,) phi = d1 - D1 (see the module docstring)."""
    bay_x, side = bay_frame(sim.layout)
    bay = np.array([bay_x, side * BAY_DEPTH])
    pos, goal = sim.positions(), sim.goals()
    heading0 = np.sign(goal[:, 0, 0] - sim.layout.spawn[0].lo[0])
    passed = heading0 * (pos[:, 0, 0] - bay[0]) > 0.4
    d1 = np.linalg.norm(pos[:, 1] - goal[:, 1], axis=-1)
    via = np.linalg.norm(pos[:, 1] - bay, axis=-1) + np.linalg.norm(bay - goal[:, 1], axis=-1)
    return np.where(passed, 0.0, d1 - via)


def two_door_potential(sim) -> np.ndarray:
    """(B,) phi = red_open + 1 - d / 3 (see the module docstring)."""
    red_open = sim.door_open[:, 0].astype(float)
    fronts = []
    for door in sim.doors:
        lo, hi = np.asarray(door.lo), np.asarray(door.hi)
        fronts.append(np.array([lo[0] - STAND_OFF, 0.5 * (lo[1] + hi[1])]))
    target = np.where(red_open[:, None] > 0, fronts[1], fronts[0])                    # (B, 2)
    d = np.linalg.norm(sim.positions() - target[:, None, :], axis=-1).min(axis=1)
    return red_open + 1.0 - np.minimum(d, 3.0) / 3.0


SHAPING = {"doors": (two_door_potential, True), "bay": (give_way_potential, False)}   # name: (phi, discounted)
