"""Two-door coordination on MuJoCo: MiniGrid's RedBlueDoors with two agents, made continuous.

Geometry: ``icwm_mj.scenes.defaults.two_door`` (three 3 x 4-cell rooms in a row on the paper's
13 x 6 grid of 0.3 m cells; red door left<->middle, blue door middle<->right; both agents start in
the left room). Rules as MiniGrid's ``RedBlueDoorEnv`` (``docs/environments.md``, two_door):

* ``interact > 0`` toggles (open <-> closed) the nearest door within reach in front of the agent:
  the door's rectangle is within ``REACH`` of the agent's surface and the direction from the agent
  to its nearest point is within ``INTERACT_HALF_ANGLE`` of the heading. A door toggles at most
  once per step however many agents interact with it. A door does not close on an agent standing
  in its gap (the toggle is refused).
* Opening blue while red was closed before the step ends the episode as a failure (reward 0,
  blue stays open); opening blue while red was open before the step is success, reward
  ``1 - 0.9 t / T`` to both agents (t = steps taken, T = 500). Red and blue opened in the same
  step is a failure (red was closed before the step), as in the original.

Physics: agents are frictionless spheres (r = 0.1, mass 1) with slide x/y joints and a yaw hinge.
Action per agent ``(forward, turn, interact)`` in [-1, 1]: a force ``FORCE * forward`` along the
heading (recomputed every substep), a yaw torque ``TORQUE * turn``; drag ``v *= 0.75`` and
``omega *= 0.75`` once per control step (as navigation), so top speed is 0.4 m/s and top turn rate
3 rad/s; contacts never turn an agent (frictionless spheres: the yaw is integrated from the motor
torque alone, which also removes MuJoCo's round-off contact torque). dt = 0.1 in 4 Euler substeps.
Doors are bodies on slide joints whose position is set kinematically each substep: a toggle slides
the door by its length within one control step (so at every observed step a door is fully open or
fully closed, the paper's s in {0, 1}). A closed door is a box geom that collides with agents, so it
really blocks the gap.

``transition = "wrap"`` (the Wrapped shift): the sides of every room are portals. After each
substep an agent whose centre came within ``agent_radius + WRAP_EPS`` of a room side re-enters at
the opposite side of the same room with its velocity unchanged, except where the side has an open
door and the agent's centre lies within the doorway's span (it walks through), or where the
re-entry point would overlap the other agent (the wall then blocks, as in the bounded rule).

State (the paper's V_full = [P_R, D_Red, D_Blue, P_G], continuous): per agent
``agent{i}.x, .y, .cos, .sin, .vx, .vy, .vyaw`` (heading as cos/sin of the yaw); per door
``door_{c}.state`` (opening fraction, 0 closed, 1 open) and ``door_{c}.x, .y`` (the closed door's
centre: fixed for a layout, ``dynamic=False``), order agent0, red door, blue door, agent1.
``partial``: the state is agent 0's view V_part,R: agent 1's seven features are MISSING whenever
agent 1 lies outside agent 0's field of view (a cone of half-angle ``FOV_HALF_ANGLE`` and range
``FOV_RANGE``, the continuous stand-in for MiniGrid's 3 x 3 directional view: 2.5 cells ahead).
Each agent's policy observation is its own view: ``[own 7, doors 6, peer 7 (0 where masked),
peer visible flag]``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from icwm_mj.envs.core import Sim, mask_missing
from icwm_mj.envs.schema import MISSING, Schema, Var
from icwm_mj.scenes.builder import Physics
from icwm_mj.scenes.defaults import TWO_DOOR_CELL
from icwm_mj.scenes.layout import draw_separated, min_separation, spawn_boxes
from icwm_mj.settings import settings_for

DT = 0.1
SUBSTEPS = 4
FORCE = 1.0                   # N at forward = 1
TORQUE = 0.03                 # N m at turn = 1 (sphere inertia 0.004 kg m^2)
DRAG = 0.25                   # linear and angular, once per control step
REACH = 0.15                  # m beyond the agent's surface (half a cell)
INTERACT_HALF_ANGLE = np.pi / 3
FOV_RANGE = 2.5 * TWO_DOOR_CELL
FOV_HALF_ANGLE = np.pi / 4
SUCCESS_DECAY = 0.9
WRAP_EPS = 0.005              # portal trigger distance inside the wall contact distance
AGENT_FEATURES = ("x", "y", "cos", "sin", "vx", "vy", "vyaw")
DOOR_ORDER = ("red", "blue")
STAND_OFF = 0.15              # interaction point: this far in front of a door's face (scripted expert, shaping)


class TwoDoor(Sim):
    name = "two_door"
    obs_modes = settings_for(name).obs_modes            # the env's record (icwm_mj.settings)
    action_dim = 3
    action_labels = ("forward", "turn", "interact")
    substeps = SUBSTEPS
    max_steps = 500

    @classmethod
    def physics(cls) -> Physics:
        return Physics(timestep=DT / SUBSTEPS, integrator="Euler", force_limit=FORCE, heading=True,
                       torque_limit=TORQUE)

    # ------------------------------------------------------------------ schema
    def state_schema(self) -> Schema:
        def agent(i: int) -> list[Var]:
            tags = ("position", "position", "heading", "heading", "velocity", "velocity", "velocity")
            return [Var(f"agent{i}.{f}", t, i) for f, t in zip(AGENT_FEATURES, tags)]

        out = agent(0)
        for c in DOOR_ORDER:
            out += [Var(f"door_{c}.state", "door"), Var(f"door_{c}.x", "door", dynamic=False),
                    Var(f"door_{c}.y", "door", dynamic=False)]
        for i in range(1, self.n_agents):
            out += agent(i)
        return Schema(tuple(out))

    # ------------------------------------------------------------------ set-up
    def _init_extra(self) -> None:
        lay, m = self.layout, self.model
        colors = [d.color for d in lay.doors]
        if sorted(colors) != sorted(DOOR_ORDER):
            raise ValueError(f"layout field 'doors': two_door needs one red and one blue door, got {colors}")
        if self.n_agents != 2:
            raise ValueError(f"layout field 'n_agents': two_door has 2 agents, got {self.n_agents}")
        self.doors = tuple(next(d for d in lay.doors if d.color == c) for c in DOOR_ORDER)
        self.door_names = tuple(d.name for d in self.doors)
        self._door_q = np.array([m.jnt_qposadr[m.joint(f"door_{d.name}/slide").id] for d in self.doors])
        self._door_v = np.array([m.jnt_dofadr[m.joint(f"door_{d.name}/slide").id] for d in self.doors])
        self._door_len = np.array([2 * d.half[0 if d.open_axis == "x" else 1] for d in self.doors])
        self._door_lo = np.array([d.lo for d in self.doors])
        self._door_hi = np.array([d.hi for d in self.doors])
        self._door_center = np.array([d.center for d in self.doors])
        n = self.n_agents
        self._yq = np.array([m.jnt_qposadr[m.joint(f"agent{i}/yaw").id] for i in range(n)])
        self._yv = np.array([m.jnt_dofadr[m.joint(f"agent{i}/yaw").id] for i in range(n)])
        self._tau = np.array([m.actuator(f"agent{i}/tau").id for i in range(n)])
        body = [m.body(f"agent{i}/body").id for i in range(n)]
        self._yaw_inertia = m.body_inertia[body, 2] + m.dof_armature[self._yv]
        self.door_open = np.zeros((self.B, 2), bool)       # the doors' toggle state
        self.door_frac = np.zeros((self.B, 2))             # opening fraction at the step start
        self.outcome = np.zeros(self.B, np.int8)           # 0 running, 1 success, -1 failure
        self.event = np.zeros(self.B, np.int8)             # outcome decided in the last step
        self._extra_keys = ("door_open", "door_frac", "outcome", "event")
        self._forward_u = np.zeros((self.B, n))
        self._last_true: np.ndarray | None = None
        rooms = lay.rooms
        self._rooms = np.array([[r.lo, r.hi] for r in rooms]) if rooms else np.zeros((0, 2, 2))
        r = lay.agent_radius
        self._cols = {f: [self.schema.index(f"agent{i}.{f}") for i in range(n)] for f in AGENT_FEATURES}
        self._agent_cols = np.array([[self.schema.index(f"agent{i}.{f}") for f in AGENT_FEATURES]
                                     for i in range(n)])
        self._door_cols = np.array([self.schema.index(f"door_{c}.{f}") for c in DOOR_ORDER
                                    for f in ("state", "x", "y")])
        self._r = r

    def _spawn(self, ids: np.ndarray) -> None:
        regions, sep = spawn_boxes(self.layout), min_separation(self.layout.agent_radius)
        for b in ids:
            pts = draw_separated(self.rng, regions, sep)   # bounded (scenes.layout.draw_separated)
            for i in range(self.n_agents):
                self.qpos[b, self._qx[i]] = pts[i]
            self.qpos[b, self._yq] = self.rng.uniform(-np.pi, np.pi, self.n_agents)
        init = np.array([d.initially_open for d in self.doors])
        self.door_open[ids] = init
        self.door_frac[ids] = init.astype(float)
        self.outcome[ids] = 0
        self.event[ids] = 0
        self._set_doors(ids, self.door_frac[ids])

    # ------------------------------------------------------------------ start-state control
    def set_door(self, name: str, open: bool, ids: Any = None) -> None:
        """Set door ``name`` (its layout name, e.g. ``"red"``) open or closed in worlds ``ids``."""
        if name not in self.door_names:
            raise KeyError(f"door {name!r}: layout has {self.door_names}")
        ids = self._ids(ids)
        k = self.door_names.index(name)
        self.door_open[ids, k] = bool(open)
        self.door_frac[ids, k] = float(bool(open))
        self._set_doors(ids, self.door_frac[ids])
        self._forward(ids)

    def set_heading(self, agent: int, yaw: Any, ids: Any = None) -> None:
        """Set agent ``agent``'s heading (radians from +x, counter-clockwise) in worlds ``ids``."""
        ids = self._ids(ids)
        self._check_agent(agent)
        self.qpos[ids, self._yq[agent]] = np.broadcast_to(np.asarray(yaw, float), (len(ids),))
        self._forward(ids)

    def headings(self) -> np.ndarray:
        """(B, n_agents) yaw angles in radians."""
        return self.qpos[:, self._yq]

    def intervene(self, var: str, delta: float, ids: Any = None) -> bool:
        """Ground-truth perturbations: ``.yaw`` rotates the yaw joint by ``delta`` (the discovery
        view's heading angle), ``.cos``/``.sin`` rotate it so that component moves by ``delta``
        (the other follows on the unit circle), ``.vyaw`` the yaw rate,
        ``door_{c}.state`` toggles the door for any non-zero ``delta`` (a door is 0 or 1 at every
        step, so a perturbation of it is a flip); door positions are fixed by the layout (False)."""
        head, _, f = var.partition(".")
        ids = self._ids(ids)
        if head.startswith("agent") and f in ("cos", "sin", "yaw", "vyaw"):
            i = int(head[5:])
            if f == "vyaw":
                self.qvel[ids, self._yv[i]] += delta
            elif f == "yaw":
                self.qpos[ids, self._yq[i]] += delta
            else:
                yaw = self.qpos[ids, self._yq[i]]
                c, s = np.cos(yaw), np.sin(yaw)
                c, s = (c + delta, s) if f == "cos" else (c, s + delta)
                self.qpos[ids, self._yq[i]] = np.arctan2(s, c)
            self.sim.forward(ids)
            return True
        if head.startswith("door_") and f == "state":
            k = DOOR_ORDER.index(head[5:])
            if delta != 0:
                flip = ~self.door_open[ids, k]
                self.door_open[ids, k] = flip
                self.door_frac[ids, k] = flip.astype(float)
                self._set_doors(ids, self.door_frac[ids])
                self.sim.forward(ids)
            return True
        if head.startswith("door_"):
            return False
        return super().intervene(var, delta, ids)

    # ------------------------------------------------------------------ dynamics
    def _set_doors(self, ids: np.ndarray, frac: np.ndarray) -> None:
        """Door joints to opening fractions ``frac`` (len(ids), 2); zero door velocity."""
        self.qpos[np.ix_(ids, self._door_q)] = frac * self._door_len
        self.qvel[np.ix_(ids, self._door_v)] = 0.0

    def _facing_doors(self) -> np.ndarray:
        """(B, n_agents, 2) bool: door k is within reach in front of agent i."""
        pos, yaw = self.positions(), self.headings()
        near = np.clip(pos[:, :, None, :], self._door_lo, self._door_hi)            # (B, n, 2, 2)
        d = near - pos[:, :, None, :]
        dist = np.linalg.norm(d, axis=-1)
        h = np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)[:, :, None, :]
        cosang = (d * h).sum(-1) / np.maximum(dist, 1e-9)
        return (dist <= self._r + REACH) & ((cosang >= np.cos(INTERACT_HALF_ANGLE)) | (dist < 1e-9))

    def _occupied(self) -> np.ndarray:
        """(B, 2) bool: some agent overlaps door k's gap (a closing door would hit it)."""
        pos = self.positions()
        near = np.clip(pos[:, :, None, :], self._door_lo, self._door_hi)
        return (np.linalg.norm(near - pos[:, :, None, :], axis=-1) < self._r + 0.01).any(axis=1)

    def _apply_actions(self, u: np.ndarray) -> None:
        wants = (u[..., 2] > 0)[..., None] & self._facing_doors()                  # (B, n, 2)
        if wants.any():  # each agent toggles its nearest reachable door
            dist = np.linalg.norm(self._door_center - self.positions()[:, :, None, :], axis=-1)
            dist = np.where(wants, dist, np.inf)
            pick = wants.any(-1, keepdims=True) & (dist == dist.min(-1, keepdims=True))
            toggle = pick.any(axis=1)                                                 # (B, 2)
        else:
            toggle = np.zeros((self.B, 2), bool)
        toggle &= ~(self.door_open & self._occupied())                              # no closing on agents
        toggle &= (self.outcome == 0)[:, None]
        red_before = self.door_open[:, 0].copy()
        self._frac0 = self.door_frac.copy()
        self.door_open ^= toggle
        blue_opened = toggle[:, 1] & self.door_open[:, 1]
        self.event = np.where(blue_opened, np.where(red_before, 1, -1), 0).astype(np.int8)
        self.outcome = np.where(self.outcome == 0, self.event, self.outcome).astype(np.int8)
        self.qvel[:, self._vx.ravel()] *= 1.0 - DRAG
        self.qvel[:, self._yv] *= 1.0 - DRAG
        self._forward_u = FORCE * u[..., 0]
        self.ctrl[:, self._tau] = TORQUE * u[..., 1]

    def _substep(self, k: int) -> None:
        yaw = self.headings()
        f = self._forward_u[..., None] * np.stack([np.cos(yaw), np.sin(yaw)], axis=-1)
        self.ctrl[:, self._act.ravel()] = f.reshape(self.B, -1)
        frac = self._frac0 + (self.door_open - self._frac0) * (k + 1) / self.substeps
        self._set_doors(np.arange(self.B), frac)
        self._yaw0, self._w0 = self.qpos[:, self._yq].copy(), self.qvel[:, self._yv].copy()

    def _after_substep(self, k: int) -> None:
        frac = self._frac0 + (self.door_open - self._frac0) * (k + 1) / self.substeps
        self._set_doors(np.arange(self.B), frac)
        # yaw: MuJoCo's semi-implicit Euler step of the motor torque alone. A frictionless sphere
        # takes no torque from contacts; this removes their round-off torque (~1e-17), so the
        # heading depends exactly on the agent's own turn action and yaw rate.
        h = self.model.opt.timestep
        w = self._w0 + h * self.ctrl[:, self._tau] / self._yaw_inertia
        self.qvel[:, self._yv] = w
        self.qpos[:, self._yq] = self._yaw0 + h * w
        if k == self.substeps - 1:
            self.door_frac = self.door_open.astype(float)
        if self.pinned.any():
            b, a = np.nonzero(self.pinned)
            self.qvel[b, self._yv[a]] = 0.0
        if self.layout.transition == "wrap":
            self._wrap()

    def _wrap(self) -> None:
        """Portals: re-enter at the opposite side of the same room, velocity unchanged."""
        r = self._r
        pos = self.positions()                                                      # (B, n, 2)
        lo, hi = self._rooms[:, 0], self._rooms[:, 1]                               # (R, 2)
        inside = ((pos[:, :, None] >= lo) & (pos[:, :, None] <= hi)).all(-1)        # (B, n, R)
        if not inside.any():
            return
        room = inside.argmax(-1)
        in_room = inside.any(-1)
        a, b = lo[room] + r + WRAP_EPS, hi[room] - r - WRAP_EPS                     # (B, n, 2)
        new = pos.copy()
        for axis in (0, 1):
            span = b[..., axis] - a[..., axis]
            low, high = pos[..., axis] < a[..., axis], pos[..., axis] > b[..., axis]
            new[..., axis] = np.where(low, pos[..., axis] + span, np.where(high, pos[..., axis] - span,
                                                                           pos[..., axis]))
        moved = in_room & (new != pos).any(-1)
        if not moved.any():
            return
        # walk through an open doorway instead of wrapping
        rlo, rhi = lo[room], hi[room]
        for k in range(2):
            dlo, dhi = self._door_lo[k], self._door_hi[k]
            for axis in (0, 1):
                o = 1 - axis
                via_low = np.isclose(dhi[axis], rlo[..., axis]) & (pos[..., axis] < a[..., axis])
                via_high = np.isclose(dlo[axis], rhi[..., axis]) & (pos[..., axis] > b[..., axis])
                within = (pos[..., o] > dlo[o]) & (pos[..., o] < dhi[o])
                moved &= ~((via_low | via_high) & within & self.door_open[:, k, None])
        # never re-enter on top of the other agent
        for i in range(self.n_agents):
            for j in range(self.n_agents):
                if i != j:
                    clash = np.linalg.norm(new[:, i] - pos[:, j], axis=-1) < 2 * r
                    moved[:, i] &= ~clash
        bi, ai = np.nonzero(moved)
        self.qpos[bi[:, None], self._qx[ai]] = new[bi, ai]

    # ------------------------------------------------------------------ state, obs, reward
    def true_state(self) -> np.ndarray:
        pos, vel, yaw = self.positions(), self.velocities(), self.headings()
        wz = self.qvel[:, self._yv]
        agents = np.concatenate([pos, np.cos(yaw)[..., None], np.sin(yaw)[..., None], vel, wz[..., None]], -1)
        frac = self.qpos[:, self._door_q] / self._door_len
        doors = np.concatenate([frac[..., None], np.broadcast_to(self._door_center, (self.B, 2, 2))], -1)
        out = np.empty((self.B, len(self.schema)))
        out[:, self._agent_cols.ravel()] = agents.reshape(self.B, -1)
        out[:, self._door_cols] = doors.reshape(self.B, -1)
        return out

    def visible(self, state: np.ndarray | None = None) -> np.ndarray:
        """(B, n_agents, n_agents) bool: agent j is in agent i's field of view (True on i == j)."""
        s = self.true_state() if state is None else state
        pos = np.stack([s[:, self._cols["x"]], s[:, self._cols["y"]]], -1)             # (B, n, 2)
        h = np.stack([s[:, self._cols["cos"]], s[:, self._cols["sin"]]], -1)
        d = pos[:, None, :, :] - pos[:, :, None, :]                                     # (B, i, j, 2)
        dist = np.linalg.norm(d, axis=-1)
        cosang = (d * h[:, :, None, :]).sum(-1) / np.maximum(dist, 1e-9)
        seen = (dist <= FOV_RANGE) & (cosang >= np.cos(FOV_HALF_ANGLE))
        return seen | np.eye(self.n_agents, dtype=bool)

    def _degrade(self, state: np.ndarray) -> np.ndarray:
        self._last_true = state
        if self.obs_mode != "partial":
            return state
        out = state.copy()
        hidden = ~self.visible(state)[:, 0, 1]
        out[np.ix_(hidden, self._agent_cols[1])] = MISSING
        return out

    def observations(self, state: np.ndarray) -> np.ndarray:
        """(B, n, 21) each agent's own view: own 7, doors 6, peer 7 (0 where unseen), seen flag.

        Under ``partial`` the views come from the true state of the latest ``state()`` call (the
        masked state is agent 0's view only, so agent 1's own features may be MISSING in it).
        """
        if self.obs_mode == "partial":
            if self._last_true is None or self._last_true.shape != state.shape:
                raise ValueError("observations: call state() first (partial views need the true state)")
            true = self._last_true
            seen = self.visible(true)
        else:
            true = state
            seen = np.ones((self.B, self.n_agents, self.n_agents), bool)
        agents = true[:, self._agent_cols]                                            # (B, n, 7)
        doors = true[:, self._door_cols]                                              # (B, 6)
        views = []
        for i in range(self.n_agents):
            j = 1 - i
            peer = np.where(seen[:, i, j, None], agents[:, j], MISSING)
            views.append(np.concatenate([agents[:, i], doors, peer, seen[:, i, j, None].astype(float)], -1))
        return mask_missing(np.stack(views, axis=1))

    def _reward(self) -> np.ndarray:
        r = np.where(self.event == 1, 1.0 - SUCCESS_DECAY * self.t / self.max_steps, 0.0)
        return np.repeat(r[:, None], self.n_agents, axis=1)

    def _terminated(self) -> np.ndarray:
        return self.outcome != 0

    @classmethod
    def interaction_zone(cls, layout, centres: np.ndarray, pin_position: np.ndarray | None = None) -> np.ndarray:
        """The corridor by the closed door(s): cells within one cell (Chebyshev) of a door closed at
        the start, on either side."""
        c = np.asarray(centres, dtype=np.float64).reshape(-1, 2)
        zone = np.zeros(len(c), bool)
        for d in (d for d in layout.doors if not d.initially_open):
            w = max(d.hi[0] - d.lo[0], d.hi[1] - d.lo[1])   # one cell: the door's length
            zone |= (np.abs(c[:, 0] - d.center[0]) <= 1.5 * w) & (np.abs(c[:, 1] - d.center[1]) <= 1.5 * w)
        return zone

    def adversarial_start(self, ids: np.ndarray) -> None:
        """Agents spawn at random in the left room as usual; the red door starts open, blue closed."""
        red, blue = self.door_names            # doors are ordered (red, blue) by colour
        self.set_door(red, True, ids)
        self.set_door(blue, False, ids)

    def success(self, result) -> np.ndarray:
        """The outcome flag: blue opened while red was open (``outcome == 1``)."""
        return np.asarray(self.outcome == 1)
