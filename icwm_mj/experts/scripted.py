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
- two_door: agent 0 drives (unicycle: forward force, yaw torque) to the cell in front of the
  red door, faces it and interacts; once red is open it drives through the doorway to the front
  of the blue door, faces it and interacts. Agent 1 parks in the left room's corner farthest from
  the red door and never interacts (two interacting agents could close red again). Both steer
  around each other.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from icwm_mj.envs.core import Sim
from icwm_mj.envs.give_way import BAY_DEPTH, bay_frame
from icwm_mj.envs.give_way import V_MAX as GW_V_MAX
from icwm_mj.envs.navigation import DRAG
from icwm_mj.envs.two_door import STAND_OFF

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
    bay_y: float = BAY_DEPTH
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
        bay_x, side = bay_frame(sim.layout)                     # bay above (+1) or below (-1)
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


def _wrap_angle(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2 * np.pi) - np.pi


@dataclass(frozen=True)
class TwoDoorScripted:
    """Red then blue, by agent 0; agent 1 parks out of the way.

    Attributes:
        stand_off: distance of the interaction point from the door's face (centre to face, m).
        arrive: distance to a waypoint at which the agent stops and turns to the door (m).
        face_tol: heading error below which the agent interacts (rad).
        avoid_radius: centre distance below which the agents steer apart (m).
    """

    stand_off: float = STAND_OFF
    arrive: float = 0.03
    face_tol: float = 0.2
    avoid_radius: float = 0.35
    env: str = "two_door"

    @property
    def id(self) -> str:
        return "scripted/two_door"

    def _front(self, lo: np.ndarray, hi: np.ndarray, side: float) -> tuple[np.ndarray, float]:
        """The interaction point in front of a door (x-facing doorway) from side -1 (west) or +1."""
        cy = 0.5 * (lo[1] + hi[1])
        x = lo[0] - self.stand_off if side < 0 else hi[0] + self.stand_off
        return np.array([x, cy]), (0.0 if side < 0 else np.pi)

    def act(self, obs: np.ndarray, sim: Sim) -> np.ndarray:
        """Actions (B, 2, 3) = (forward, turn, interact) from the true state of ``sim``."""
        from icwm_mj.envs.two_door import DRAG as TD_DRAG
        from icwm_mj.envs.two_door import DT, FORCE, TORQUE
        B = sim.B
        pos, vel, yaw = sim.positions(), sim.velocities(), sim.headings()
        omega = sim.qvel[:, sim._yv]
        red_lo, red_hi = np.asarray(sim.doors[0].lo), np.asarray(sim.doors[0].hi)
        blue_lo, blue_hi = np.asarray(sim.doors[1].lo), np.asarray(sim.doors[1].hi)
        red_front, red_yaw = self._front(red_lo, red_hi, -1.0)
        blue_front, blue_yaw = self._front(blue_lo, blue_hi, -1.0)
        red_open = sim.door_open[:, 0]
        # agent 0: red front -> through the red doorway -> blue front
        through = np.array([red_hi[0] + 2 * sim.layout.agent_radius, 0.5 * (red_lo[1] + red_hi[1])])
        x0 = pos[:, 0, 0]
        beyond = x0 > red_hi[0] + 0.05
        w0 = np.where(~red_open[:, None], red_front, np.where(beyond[:, None], blue_front, through))
        face0 = np.where(~red_open, red_yaw, np.where(beyond, blue_yaw, np.nan))
        # agent 1: the left-room corner farthest from the red door
        left = sim.layout.rooms[0]
        r = sim.layout.agent_radius + 0.05
        corners = np.array([[left.lo[0] + r, left.lo[1] + r], [left.lo[0] + r, left.hi[1] - r]])
        park = corners[np.argmax(np.linalg.norm(corners - red_front, axis=1))]
        w1 = np.broadcast_to(park, (B, 2))
        way = np.stack([w0, w1], axis=1)                                       # (B, 2, 2)
        face = np.stack([face0, np.full(B, np.nan)], axis=1)                   # (B, 2)
        to = way - pos
        dist = np.linalg.norm(to, axis=-1)
        # steer apart: add a push away from the other agent (agent 1 yields more)
        rel = pos - pos[:, ::-1]
        d = np.linalg.norm(rel, axis=-1, keepdims=True)
        push = np.clip((self.avoid_radius - d) / self.avoid_radius, 0.0, 1.0) * rel / np.maximum(d, 1e-9)
        push = push * np.array([0.3, 1.0])[None, :, None]
        v_des = _clip_norm(2.0 * to, 0.4) + 0.4 * push
        arrived = dist < self.arrive
        want_yaw = np.where(arrived & ~np.isnan(face), np.nan_to_num(face),
                            np.arctan2(v_des[..., 1], v_des[..., 0]))
        err = _wrap_angle(want_yaw - yaw)
        settle = arrived & np.isnan(face)                                      # parked: hold heading
        err = np.where(settle, 0.0, err)
        keep = 1.0 - TD_DRAG
        inertia = sim.model.body_inertia[sim.model.jnt_bodyid[sim.model.joint("agent0/yaw").id], 2]
        w_gain = TORQUE / inertia * DT                                         # yaw rate per unit turn per step
        omega_des = np.clip(4.0 * err, -3.0, 3.0)
        turn = np.clip((omega_des - keep * omega) / w_gain, -1.0, 1.0)
        head = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        speed = np.linalg.norm(v_des, axis=-1) * np.clip(np.cos(err), 0.0, 1.0) ** 2
        speed = np.where(arrived, 0.0, speed)
        v_fwd = (vel * head).sum(-1)
        forward = np.clip((speed - keep * v_fwd) / (FORCE * DT), -1.0, 1.0)
        at_door = arrived[:, 0] & ~np.isnan(face0) & (np.abs(err[:, 0]) < self.face_tol)
        speed_ok = np.linalg.norm(vel[:, 0], axis=-1) < 0.05
        interact = np.full((B, 2), -1.0)
        interact[:, 0] = np.where(at_door & speed_ok, 1.0, -1.0)
        return np.stack([forward, turn, interact], axis=-1)
