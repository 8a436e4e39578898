"""VMAS give_way on MuJoCo: two agents swap ends of a one-lane corridor with a passing bay.

Geometry: ``icwm_mj.scenes.defaults.give_way`` (5.0 x 0.4 corridor, 0.4 x 0.48 bay). Physics as
VMAS (``docs/environments.md``, give_way and VMAS physics): r = 0.16, mass 1, dt = 0.05 in 5 Euler substeps, no
drag, Coulomb-like linear friction 0.1, per-component velocity clamp 0.5. The action u in [-1, 1]^2
is a desired velocity ``v_des = 0.5 u`` (VMAS's Box[-0.5, 0.5]^2, rescaled so every env shares the
[-1, 1] action box), clamped to norm 0.5, zeroed below norm 0.08, and tracked by VMAS's PID
(standard form, gain 2, integral time 6, derivative time 0.002, windup clamp 33) run once per
control step; the force is clamped to +-1.1 per component and held over the substeps. Friction
and the velocity clamp act in every substep through ``qfrc_applied`` (so MuJoCo's own position
update sees the clamped velocity, as in VMAS); contacts are MuJoCo's.

Reward (shared): the sum over both agents of the decrease in goal distance, +0.01 on steps where
both are within 0.08 of their goals. No termination; 500-step episodes.

State: ``agent{i}.x, .y, .vx, .vy`` for both agents, then ``rel.dx = |x0 - x1|``,
``rel.dy = |y0 - y1|``. ``noisy``: uniform +-0.03 noise on every position and velocity (the
relative separation is computed from the noisy positions).
"""

from __future__ import annotations

import numpy as np

from icwm_mj.envs.core import Sim
from icwm_mj.envs.schema import Schema, Var, planar_kinematics
from icwm_mj.scenes.builder import Physics
from icwm_mj.scenes.layout import draw_separated, min_separation, rect_distance, spawn_boxes
from icwm_mj.settings import settings_for

V_MAX = 0.5
MIN_INPUT_NORM = 0.08
FRICTION = 0.1
F_MAX = 1.1
PID_GAIN, PID_INTEGRAL_T, PID_DERIVATIVE_T = 2.0, 6.0, 0.002
DT = 0.05
WINDUP = 0.5 * F_MAX * PID_INTEGRAL_T / (DT * PID_GAIN)    # 33
GOAL_RADIUS = 0.08
ADVERSARIAL_OFFSET = 0.2    # adversarial start: each agent 0.2 from the side's spawn point (2 r = 0.32 < 0.4 apart)
FINAL_REWARD = 0.01
NOISE = 0.03
BAY_DEPTH = 0.45             # y (bay side up) of the yield point inside the bay (scripted expert, shaping)


def bay_frame(layout) -> tuple[float, float]:
    """(x of the bay's centre, side: +1 bay above the corridor, -1 below), read from the layout's
    bay (``rooms[1]``)."""
    bay = layout.rooms[1]
    return 0.5 * (bay.lo[0] + bay.hi[0]), (1.0 if bay.lo[1] > 0 else -1.0)


def bay_regions(layout, centres: np.ndarray) -> np.ndarray:
    """``(k,)`` labels ``"notch"``, ``"connector"`` or ``"wall"`` of cell centres.

    notch: the swept agent's disc does not fit in the corridor (``rooms[0]``), i.e. it sits in the
    bay; connector: a corridor cell whose disc overlaps the bay's x-extent (the bay's mouth);
    wall: every other corridor cell (the straight stretch).
    """
    if layout.env != "give_way" or len(layout.rooms) < 2:
        raise ValueError(f"layout: give_way regions need a give_way layout with a bay, got {layout.env!r}")
    c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
    corridor, bay = layout.rooms[0], layout.rooms[1]
    r = layout.agent_radius
    tol = 1e-9
    in_corridor = (np.abs(c[:, 1] - corridor.center[1]) <= corridor.half[1] - r + tol)
    mouth = np.abs(c[:, 0] - bay.center[0]) <= bay.half[0] + r
    return np.where(~in_corridor, "notch", np.where(mouth, "connector", "wall"))


class GiveWay(Sim):
    name = "give_way"
    obs_modes = settings_for(name).obs_modes            # the env's record (icwm_mj.settings)
    substeps = 5
    max_steps = 500

    @classmethod
    def physics(cls) -> Physics:
        return Physics(timestep=DT / cls.substeps, integrator="Euler", force_limit=F_MAX)

    def state_schema(self) -> Schema:
        out: list[Var] = []
        for i in range(self.n_agents):
            out += planar_kinematics(i)
        out += [Var("rel.dx", "relative"), Var("rel.dy", "relative")]
        return Schema(tuple(out))

    def _init_extra(self) -> None:
        n = self.n_agents
        self.prev_dist = np.zeros((self.B, n))
        self.pid_accum = np.zeros((self.B, n, 2))
        self.pid_prev = np.zeros((self.B, n, 2))
        self._extra_keys = ("prev_dist", "pid_accum", "pid_prev")
        self._noise_cols = np.array(self.schema.indices(tag="position") + self.schema.indices(tag="velocity"))

    def _spawn(self, ids: np.ndarray) -> None:
        """Each agent uniform in its spawn region; where two regions come closer than
        ``min_separation`` (a shared region, say), the bounded separated draw of navigation."""
        lay = self.layout
        regions, sep = spawn_boxes(lay), min_separation(lay.agent_radius)
        apart = all(rect_distance(a, b) >= sep for k, a in enumerate(regions) for b in regions[:k])
        if apart:                     # no draw can overlap: one vectorised draw per agent
            for i, region in enumerate(regions):
                self.qpos[np.ix_(ids, self._qx[i])] = self.rng.uniform(region.lo, region.hi, (len(ids), 2))
        else:
            for b in ids:
                self.qpos[b, self._qx.ravel()] = draw_separated(self.rng, regions, sep).ravel()
        for i in range(self.n_agents):
            self.mocap[ids, self._goal_mocap[i], :2] = lay.goals[i]

    def _after_placement(self, ids: np.ndarray) -> None:
        self.prev_dist[ids] = self.goal_distances()[ids]
        self.pid_accum[ids] = 0.0
        self.pid_prev[ids] = 0.0

    def _apply_actions(self, u: np.ndarray) -> None:
        v_des = V_MAX * u
        norm = np.linalg.norm(v_des, axis=-1, keepdims=True)
        v_des = np.where(norm > V_MAX, v_des * V_MAX / np.maximum(norm, 1e-12), v_des)
        v_des = np.where(np.linalg.norm(v_des, axis=-1, keepdims=True) < MIN_INPUT_NORM, 0.0, v_des)
        idle = np.linalg.norm(v_des, axis=-1, keepdims=True) < 1e-3      # PID reset
        self.pid_accum = np.where(idle, 0.0, self.pid_accum)
        self.pid_prev = np.where(idle, 0.0, self.pid_prev)
        err = v_des - self.velocities()
        self.pid_accum = np.clip(self.pid_accum + DT * err, -WINDUP, WINDUP)
        rate = PID_DERIVATIVE_T * (err - self.pid_prev) / DT
        self.pid_prev = err
        force = PID_GAIN * (err + self.pid_accum / PID_INTEGRAL_T + rate)  # mass 1
        self._force = np.clip(force, -F_MAX, F_MAX)
        self.ctrl[:, self._act.ravel()] = self._force.reshape(self.B, -1)

    def _substep(self, k: int) -> None:
        v = self.velocities()
        h = self.model.opt.timestep
        speed = np.linalg.norm(v, axis=-1, keepdims=True)
        friction = -(v / np.where(speed == 0, 1e-8, speed)) * np.minimum(FRICTION, np.abs(v) / h)
        friction = np.where(speed == 0, 0.0, friction)
        # VMAS clamps the velocity before its position update; as a force, MuJoCo's Euler step
        # then moves the agent with the clamped velocity.
        v_next = v + (self._force + friction) * h
        clamp = (np.clip(v_next, -V_MAX, V_MAX) - v_next) / h
        self.qfrc[:, self._vx.ravel()] = (friction + clamp).reshape(self.B, -1)

    def _after_substep(self, k: int) -> None:
        # contact forces are MuJoCo's: clamp again afterwards so |v| <= 0.5 per component holds
        self.qvel[:, self._vx.ravel()] = np.clip(self.qvel[:, self._vx.ravel()], -V_MAX, V_MAX)

    def true_state(self) -> np.ndarray:
        pos, vel = self.positions(), self.velocities()
        return self._with_relative(np.concatenate([pos, vel], axis=-1).reshape(self.B, -1))

    def _with_relative(self, kin: np.ndarray) -> np.ndarray:
        """(B, 4n) kinematics -> (B, 4n + 2) with |x0 - x1|, |y0 - y1| appended."""
        rel = np.abs(kin[:, 0:2] - kin[:, 4:6])
        return np.concatenate([kin, rel], axis=1)

    def _degrade(self, state: np.ndarray) -> np.ndarray:
        if self.obs_mode != "noisy":
            return state
        kin = state[:, :4 * self.n_agents] + self.rng.uniform(-NOISE, NOISE, (self.B, 4 * self.n_agents))
        return self._with_relative(kin)

    def observations(self, state: np.ndarray) -> np.ndarray:
        kin = state[:, :4 * self.n_agents].reshape(self.B, self.n_agents, 4)
        other = kin[:, ::-1, :2]
        return np.concatenate([kin, kin[..., :2] - other], axis=-1)

    def _reward(self) -> np.ndarray:
        dist = self.goal_distances()
        shaping = (self.prev_dist - dist).sum(axis=1, keepdims=True)
        self.prev_dist = dist
        final = np.where((dist < GOAL_RADIUS).all(axis=1, keepdims=True), FINAL_REWARD, 0.0)
        return np.broadcast_to(shaping + final, (self.B, self.n_agents)).copy()

    def _terminated(self) -> np.ndarray:
        return np.zeros(self.B, bool)

    @classmethod
    def interaction_zone(cls, layout, centres: np.ndarray, pin_position: np.ndarray | None = None) -> np.ndarray:
        """The bay: the cells where the swept agent's disc does not fit in the corridor."""
        return bay_regions(layout, centres) == "notch"

    def adversarial_start(self, ids: np.ndarray) -> None:
        """Both agents at the same end (left or right, drawn per episode), green (agent 1) strictly
        left of blue (agent 0), ``ADVERSARIAL_OFFSET`` from that end's spawn point, with VMAS's
        +-0.02 spawn noise."""
        side = np.where(self.rng.random(len(ids)) < 0.5, -1.0, 1.0)
        noise = self.rng.uniform(-0.02, 0.02, (len(ids), 2, 2))
        centre = 2.0 * side
        green = np.stack([centre - ADVERSARIAL_OFFSET, np.zeros_like(centre)], axis=1) + noise[:, 1]
        blue = np.stack([centre + ADVERSARIAL_OFFSET, np.zeros_like(centre)], axis=1) + noise[:, 0]
        self.place(0, blue, velocity=(0.0, 0.0), ids=ids)
        self.place(1, green, velocity=(0.0, 0.0), ids=ids)

    def success(self, result) -> np.ndarray:
        """Both agents within ``GOAL_RADIUS`` of their goals at the same step (the env's final-reward
        condition; give_way never terminates, so episodes run the full 500 steps)."""
        return (np.linalg.norm(self.positions() - self.goals(), axis=-1) < GOAL_RADIUS).all(axis=1)
