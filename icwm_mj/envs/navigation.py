"""VMAS navigation on MuJoCo: N holonomic spheres driving to their own goals.

Physics as VMAS (``docs/environments.md``, navigation and VMAS physics): sphere r = 0.1, mass 1, force actions in
[-1, 1]^2 clipped radially to norm 1, dt = 0.1 in 2 semi-implicit Euler substeps of 0.05 s, drag
as ``v *= 0.75`` once per control step (reproduces VMAS free motion exactly), an arena bounded by
walls so centres stay in [-1, 1]^2, goals as non-colliding mocap sites, 12 lidar rays of range
0.35 that see other agents. Reward (shared, as VMAS ``shared_rew=True``): sum over agents of the
decrease in goal distance, +0.01 on steps where every agent is within 0.05 of its goal, and -1 to
each agent per other agent within a surface gap of 0.005. Terminated when every agent is within
0.1 of its goal; truncated at 500 steps.

State per agent i (the paper's V_full): ``agent{i}.x, .y, .vx, .vy``, the goal offsets
``agent{i}.goal{j}.dx/.dy = pos_i - goal_j`` for every agent j, and ``agent{i}.lidar00..11``
(distance, 0.35 = nothing seen). ``partial``: offsets to peers' goals (j != i) are MISSING.
"""

from __future__ import annotations

import numpy as np

from icwm_mj.envs.core import Sim, mask_missing
from icwm_mj.envs.schema import MISSING, Schema, Var, planar_kinematics
from icwm_mj.envs.sensors import lidar, ray_directions
from icwm_mj.scenes.builder import Physics
from icwm_mj.scenes.layout import draw_separated, min_separation, spawn_boxes
from icwm_mj.settings import settings_for

DRAG = 0.25
N_RAYS = 12
LIDAR_RANGE = 0.35
GOAL_RADIUS = 0.05           # reward: on goal
DONE_RADIUS = 0.1            # termination: every agent within the agent radius of its goal
FINAL_REWARD = 0.01
COLLISION_PENALTY = -1.0
COLLISION_GAP = 0.005
SPAWN_MIN_DIST = 0.25        # 2r + 0.05 between any two of agents and goals (scenes.layout.min_separation)


class Navigation(Sim):
    name = "navigation"
    obs_modes = settings_for(name).obs_modes            # the env's record (icwm_mj.settings)
    substeps = 2
    max_steps = 500

    @classmethod
    def physics(cls) -> Physics:
        return Physics(timestep=0.05, integrator="Euler", force_limit=1.0, lidar_rays=N_RAYS,
                       lidar_range=LIDAR_RANGE)

    def state_schema(self) -> Schema:
        out: list[Var] = []
        for i in range(self.n_agents):
            out += planar_kinematics(i)
            for j in range(self.n_agents):
                out += [Var(f"agent{i}.goal{j}.dx", "goal", i), Var(f"agent{i}.goal{j}.dy", "goal", i)]
            out += [Var(f"agent{i}.lidar{k:02d}", "lidar", i) for k in range(N_RAYS)]
        return Schema(tuple(out))

    def _init_extra(self) -> None:
        self.prev_dist = np.zeros((self.B, self.n_agents))
        self._extra_keys = ("prev_dist",)
        self._dirs = ray_directions(N_RAYS)
        self._src, self._dst = np.nonzero(~np.eye(self.n_agents, dtype=bool))  # pairs, grouped by i
        self._block = 4 + 2 * self.n_agents + N_RAYS
        peer = np.ones((self.n_agents, self.n_agents), bool) & ~np.eye(self.n_agents, dtype=bool)
        cols = [i * self._block + 4 + 2 * j + c for i in range(self.n_agents)
                for j in range(self.n_agents) if peer[i, j] for c in (0, 1)]
        self._peer_goal_cols = np.array(cols, dtype=np.int64)

    def _spawn(self, ids: np.ndarray) -> None:
        """Agents first (each in its own spawn region, or the shared one), then random goals in
        ``goal_region`` (VMAS order), all pairwise ``min_separation`` apart; fixed ``goals`` are
        used as given. Bounded: see :func:`~icwm_mj.scenes.layout.draw_separated`."""
        lay, n = self.layout, self.n_agents
        boxes, sep = spawn_boxes(lay), min_separation(lay.agent_radius)
        for b in ids:
            pts = draw_separated(self.rng, boxes, sep)
            self.qpos[b, self._qx.ravel()] = pts[:n].ravel()
            self.mocap[b, self._goal_mocap, :2] = pts[n:] if len(pts) > n else np.asarray(lay.goals, float)

    def intervene(self, var: str, delta: float, ids=None) -> bool:
        """Goal offsets ``agent{i}.goal{j}.dx/dy = pos_i - goal_j``: shift goal j by -delta."""
        head, _, rest = var.partition(".")
        if rest.startswith("goal"):
            j, axis = rest[4:].split(".")
            ids = self._ids(ids)
            self.mocap[ids, self._goal_mocap[int(j)], "xy".index(axis[1])] -= delta
            self.sim.forward(ids)
            return True
        return super().intervene(var, delta, ids)

    def _after_placement(self, ids: np.ndarray) -> None:
        self.prev_dist[ids] = self.goal_distances()[ids]

    def _apply_actions(self, u: np.ndarray) -> None:
        norm = np.linalg.norm(u, axis=-1, keepdims=True)
        u = np.where(norm > 1.0, u / np.maximum(norm, 1e-12), u)        # radial clip to |u| <= 1
        self.qvel[:, self._vx.ravel()] *= 1.0 - DRAG                     # VMAS drag, once per step
        self.ctrl[:, self._act.ravel()] = u.reshape(self.B, -1)

    def true_state(self) -> np.ndarray:
        pos, vel, goals = self.positions(), self.velocities(), self.goals()
        offsets = pos[:, :, None, :] - goals[:, None, :, :]                 # (B, i, j, 2)
        rays = lidar(pos, self.layout.agent_radius, self._dirs, LIDAR_RANGE)
        blocks = np.concatenate([pos, vel, offsets.reshape(self.B, self.n_agents, -1), rays], axis=-1)
        return blocks.reshape(self.B, -1)

    def _degrade(self, state: np.ndarray) -> np.ndarray:
        if self.obs_mode == "partial":
            state = state.copy()
            state[:, self._peer_goal_cols] = MISSING
        return state

    def observations(self, state: np.ndarray) -> np.ndarray:
        obs = state.reshape(self.B, self.n_agents, self._block)
        return mask_missing(obs) if self.obs_mode == "partial" else obs.copy()

    def _reward(self) -> np.ndarray:
        pos = self.positions()
        diff = pos - self.goals()
        dist = np.sqrt((diff * diff).sum(-1))
        shaping = (self.prev_dist - dist).sum(axis=1, keepdims=True)
        self.prev_dist = dist
        final = FINAL_REWARD * (dist < GOAL_RADIUS).all(axis=1, keepdims=True)
        rel = pos[:, self._src] - pos[:, self._dst]                     # ordered pairs i != j
        touch = (2 * self.layout.agent_radius + COLLISION_GAP) ** 2     # surface gap <= 0.005
        hits = ((rel * rel).sum(-1) <= touch).reshape(self.B, self.n_agents, self.n_agents - 1).sum(axis=2)
        return shaping + final + COLLISION_PENALTY * hits

    @classmethod
    def interaction_zone(cls, layout, centres: np.ndarray, pin_position: np.ndarray | None = None) -> np.ndarray:
        """The pinned agent's lidar disc (``LIDAR_RANGE`` around ``pin_position``)."""
        if pin_position is None:
            raise ValueError("pin_position: navigation's zone is the pinned agent's lidar disc")
        c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        return np.hypot(*(c - np.asarray(pin_position, dtype=np.float64)).T) <= LIDAR_RANGE

    def adversarial_start(self, ids: np.ndarray) -> None:
        """Agent i starts at rest on goal (i + 1) mod n: a head-on swap for 2 agents, a cyclic one for 3/4."""
        goals = self.goals()[ids]
        for i in range(self.n_agents):
            self.place(i, goals[:, (i + 1) % self.n_agents], velocity=(0.0, 0.0), ids=ids)

    def _terminated(self) -> np.ndarray:
        return (self.prev_dist < DONE_RADIUS).all(axis=1)     # _reward has just set the distances
