"""The batched multi-agent simulator on ``mujoco.batch.Batch``.

:class:`Sim` owns B worlds of one compiled scene and steps them together (closed loop, one C call
per substep for all worlds; bit-identical to looping ``mj_step`` over single worlds). Env classes
(navigation, give_way, two_door) subclass it and supply the schema, spawn rule, action mapping,
observation, reward and termination; the base class does validation, pins, placement, snapshots
and blow-up detection.

Array conventions: ``state`` (B, n_state) in the env's :class:`~icwm_mj.envs.schema.Schema`,
``obs`` (B, n_agents, obs_dim) policy inputs, ``actions`` (B, n_agents, action_dim) in [-1, 1],
``reward`` (B, n_agents), ``terminated``/``truncated`` (B,) bool.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, ClassVar

import mujoco
import numpy as np
from mujoco import batch as mjbatch

from icwm_mj.envs.schema import MISSING, Schema, Var
from icwm_mj.scenes.builder import Physics, build_model
from icwm_mj.scenes.layout import Layout
from icwm_mj.settings import check_args

ACTION_TOL = 1e-6


class ActionError(ValueError):
    """Actions are non-finite, out of range or the wrong shape."""


class PhysicsError(RuntimeError):
    """The simulation blew up (MuJoCo warning or non-finite state); ``worlds`` lists which."""

    def __init__(self, message: str, worlds: list[int]):
        self.worlds = worlds
        super().__init__(message)


@dataclass
class StepResult:
    """What one step of all B worlds returns."""

    state: np.ndarray       # (B, n_state) next state, observation mode applied
    obs: np.ndarray         # (B, n_agents, obs_dim) next policy inputs
    reward: np.ndarray      # (B, n_agents)
    terminated: np.ndarray  # (B,) bool: the task ended (success or failure)
    truncated: np.ndarray   # (B,) bool: the step limit was reached
    info: dict[str, Any] = field(default_factory=dict)


@dataclass
class SimState:
    """A full snapshot of all worlds: MuJoCo state rows plus the env's own per-world arrays."""

    physics: np.ndarray
    extra: dict[str, np.ndarray]


class Sim:
    """B worlds of one env. Subclasses set the class attributes and implement the ``_`` hooks."""

    name: ClassVar[str]
    obs_modes: ClassVar[tuple[str, ...]] = ("full",)
    action_dim: ClassVar[int] = 2
    action_labels: ClassVar[tuple[str, ...]] = ("ux", "uy")
    substeps: ClassVar[int] = 1
    max_steps: ClassVar[int] = 500

    def __init__(self, layout: Layout, *, obs: str = "full", batch: int = 1, seed: int = 0,
                 nthread: int = 1):
        if layout.env != self.name:
            raise ValueError(f"layout.env {layout.env!r} does not match env {self.name!r}")
        check_args(self.name, obs=obs)
        if not isinstance(batch, int) or batch < 1:
            raise ValueError(f"batch must be a positive integer, got {batch!r}")
        self.layout = layout
        self.obs_mode = obs
        self.n_agents = layout.n_agents
        self.B = batch
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        # the lidar is computed here, so the stepping model leaves out the visual ray sites
        self.model, self.xml = build_model(layout, self.physics(), rig=False)
        self.sim = mjbatch.Batch(self.model, batch, nthread=nthread)
        self.qpos = self.sim.bind("qpos")
        self.qvel = self.sim.bind("qvel")
        self.ctrl = self.sim.bind("ctrl")
        self.qfrc = self.sim.bind("qfrc_applied")
        self.mocap = self.sim.bind("mocap_pos")
        m = self.model
        self._qx = np.array([[m.jnt_qposadr[m.joint(f"agent{i}/{a}").id] for a in "xy"] for i in range(self.n_agents)])
        self._vx = np.array([[m.jnt_dofadr[m.joint(f"agent{i}/{a}").id] for a in "xy"] for i in range(self.n_agents)])
        self._q_slice, self._v_slice = self._contiguous(self._qx), self._contiguous(self._vx)
        self._act = np.array([[m.actuator(f"agent{i}/f{a}").id for a in "xy"] for i in range(self.n_agents)])
        # goals are optional (two_door has none): goals() is then (B, 0, 2)
        has_goals = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "goal0/body") >= 0
        self._goal_mocap = np.array([m.body_mocapid[m.body(f"goal{i}/body").id] for i in range(self.n_agents)]
                                    if has_goals else [], dtype=np.int64)
        self.t = np.zeros(batch, np.int64)
        self.pinned = np.zeros((batch, self.n_agents), bool)
        self.pin_pos = np.zeros((batch, self.n_agents, 2))
        self._warn = self.sim.warning[..., 0].copy()
        self.schema = self.state_schema()
        self.action_schema = Schema(tuple(Var(f"agent{i}.{c}", "action", i) for i in range(self.n_agents)
                                          for c in self.action_labels))
        self._extra_keys: tuple[str, ...] = ()
        cls = type(self)
        self._substep_hooks = cls._substep is not Sim._substep or cls._after_substep is not Sim._after_substep
        self._init_extra()
        self.reset()

    # ------------------------------------------------------------------ hooks (subclasses)
    @classmethod
    def physics(cls) -> Physics:
        raise NotImplementedError

    def state_schema(self) -> Schema:
        raise NotImplementedError

    def _init_extra(self) -> None:
        """Allocate the env's per-world arrays; list their attribute names in _extra_keys."""

    def _spawn(self, ids: np.ndarray) -> None:
        """Draw start positions (and goals) for worlds ``ids`` with ``self.rng``."""
        raise NotImplementedError

    def _after_placement(self, ids: np.ndarray) -> None:
        """Refresh derived per-world quantities (shaping distances, controllers) after a reset."""

    def _apply_actions(self, u: np.ndarray) -> None:
        """Write the validated actions (B, n_agents, action_dim) into ctrl and per-step state."""
        raise NotImplementedError

    def _substep(self, k: int) -> None:
        """Called before substep ``k`` (0..substeps-1); default none."""

    def _after_substep(self, k: int) -> None:
        """Called after substep ``k``; default none."""

    def true_state(self) -> np.ndarray:
        """(B, n_state) noiseless, unmasked state."""
        raise NotImplementedError

    def _degrade(self, state: np.ndarray) -> np.ndarray:
        """Apply the observation mode to a true state (mask with MISSING, add noise)."""
        return state

    def observations(self, state: np.ndarray) -> np.ndarray:
        """(B, n_agents, obs_dim) policy inputs from a (degraded) state; MISSING shown as 0."""
        raise NotImplementedError

    def _reward(self) -> np.ndarray:
        raise NotImplementedError

    def _terminated(self) -> np.ndarray:
        raise NotImplementedError

    def success(self, result: StepResult) -> np.ndarray:
        """(B,) bool: the task succeeded at the step that returned ``result`` (an episode succeeds
        if this holds at any of its steps; :mod:`icwm_mj.experts.score`). Default: the env's
        termination."""
        return np.asarray(result.terminated, bool)

    @classmethod
    def interaction_zone(cls, layout: Layout, centres: np.ndarray,
                         pin_position: np.ndarray | None = None) -> np.ndarray:
        """``(k,)`` bool: which of the cell ``centres`` lie in the env's a-priori interaction zone
        (where agents must interact; :mod:`icwm_mj.evaluation.error_density`). ``pin_position``: the
        pinned agent of a grid probe. An env without one does not override this."""
        raise ValueError(f"layout: no interaction zone defined for env {layout.env!r}")

    def adversarial_start(self, ids: np.ndarray) -> None:
        """Put the freshly reset worlds ``ids`` into the env's adversarial start state (the paper's
        Appendix "Evaluation Dataset Configuration"; :func:`icwm_mj.collect.adversarial_start`).
        An env without one does not override this."""
        raise ValueError(f"no adversarial start defined for env {self.name!r}")

    # ------------------------------------------------------------------ public API
    @property
    def obs_dim(self) -> int:
        # from the noiseless state: a shape query must not draw observation noise from self.rng
        return int(self.observations(self.true_state()).shape[-1])

    def positions(self) -> np.ndarray:
        """(B, n_agents, 2) agent centres (a copy)."""
        return self._gather(self.qpos, self._qx, self._q_slice)

    def velocities(self) -> np.ndarray:
        """(B, n_agents, 2) agent velocities (a copy)."""
        return self._gather(self.qvel, self._vx, self._v_slice)

    @staticmethod
    def _contiguous(cols: np.ndarray) -> slice | None:
        """The slice covering ``cols`` (row-major) when they are consecutive, else None."""
        flat = cols.ravel()
        return slice(int(flat[0]), int(flat[-1]) + 1) if (np.diff(flat) == 1).all() else None

    @staticmethod
    def _gather(rows: np.ndarray, cols: np.ndarray, cut: slice | None) -> np.ndarray:
        if cut is not None:  # contiguous joints: a slice copy beats fancy indexing
            return rows[:, cut].reshape(rows.shape[0], *cols.shape).copy()
        return rows[:, cols]

    def goals(self) -> np.ndarray:
        """(B, n_agents, 2) goal positions; (B, 0, 2) for an env without goals (two_door)."""
        return self.mocap[:, self._goal_mocap, :2]

    def goal_distances(self) -> np.ndarray:
        """(B, n_agents) distance of each agent's centre from its own goal."""
        diff = self.positions() - self.goals()
        return np.sqrt((diff * diff).sum(-1))

    def state(self) -> np.ndarray:
        """(B, n_state) the current state with the observation mode applied."""
        return self._degrade(self.true_state())

    def _ids(self, ids: Any) -> np.ndarray:
        out = np.arange(self.B) if ids is None else np.atleast_1d(np.asarray(ids, dtype=np.int64))
        if out.size and (out.min() < 0 or out.max() >= self.B):
            raise IndexError(f"world ids {out.tolist()} out of range for batch {self.B}")
        return out

    def reset(self, ids: Any = None, *, seed: int | None = None) -> np.ndarray:
        """Start new episodes in worlds ``ids`` (all by default); returns the (B, n_state) state."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        ids = self._ids(ids)
        self.sim.reset(ids, stage=mujoco.mjtStage.mjSTAGE_NONE)
        self.t[ids] = 0
        self.pinned[ids] = False
        self._spawn(ids)
        self._forward(ids)
        return self.state()

    def place(self, agent: int, position: Any = None, velocity: Any = None, ids: Any = None) -> None:
        """Set an agent's position and/or velocity in worlds ``ids`` (start-state control)."""
        ids = self._ids(ids)
        self._check_agent(agent)
        if position is not None:
            p = np.broadcast_to(np.asarray(position, float), (len(ids), 2))
            self.qpos[np.ix_(ids, self._qx[agent])] = p
            self.pin_pos[ids, agent] = np.where(self.pinned[ids, agent, None], p, self.pin_pos[ids, agent])
        if velocity is not None:
            self.qvel[np.ix_(ids, self._vx[agent])] = np.broadcast_to(np.asarray(velocity, float), (len(ids), 2))
        self._forward(ids)

    def set_goal(self, agent: int, position: Any, ids: Any = None) -> None:
        """Move agent ``agent``'s goal in worlds ``ids``."""
        ids = self._ids(ids)
        self._check_agent(agent)
        if not len(self._goal_mocap):
            raise ValueError(f"env {self.name!r} has no goals to set")
        self.mocap[ids, self._goal_mocap[agent], :2] = np.broadcast_to(np.asarray(position, float), (len(ids), 2))
        self._forward(ids)

    def pin(self, agent: int, position: Any = None, ids: Any = None) -> None:
        """Hold an agent fixed (zero velocity) at ``position`` (default: where it is) until reset."""
        ids = self._ids(ids)
        self._check_agent(agent)
        if position is not None:
            self.qpos[np.ix_(ids, self._qx[agent])] = np.broadcast_to(np.asarray(position, float), (len(ids), 2))
        self.pin_pos[ids, agent] = self.qpos[np.ix_(ids, self._qx[agent])]
        self.qvel[np.ix_(ids, self._vx[agent])] = 0.0
        self.pinned[ids, agent] = True
        self._forward(ids)

    def intervene(self, var: str, delta: float, ids: Any = None) -> bool:
        """Shift the physical quantity behind state variable ``var`` by ``delta`` in worlds ``ids``.

        Used by the ground-truth graph. Returns False for variables with no physical counterpart
        of their own (lidar, relative separation: functions of positions), which are left alone.
        Handles ``agent{i}.x/.y/.vx/.vy``; envs extend it for their other variables.
        """
        ids = self._ids(ids)
        agent, _, field_name = var.partition(".")
        if agent.startswith("agent") and field_name in ("x", "y", "vx", "vy"):
            i = int(agent[5:])
            if field_name in ("x", "y"):
                self.qpos[ids, self._qx[i, "xy".index(field_name)]] += delta
            else:
                self.qvel[ids, self._vx[i, "xy".index(field_name[1])]] += delta
            self.sim.forward(ids)
            return True
        return False

    def get_state(self) -> SimState:
        """A snapshot of every world (restore it with :meth:`set_state`)."""
        extra = {k: np.copy(getattr(self, k)) for k in ("t", "pinned", "pin_pos") + self._extra_keys}
        extra["rng"] = np.array(self.rng.bit_generator.state, dtype=object)
        return SimState(self.sim.state.copy(), extra)

    def set_state(self, snapshot: SimState) -> None:
        self.sim.state[...] = snapshot.physics
        for k, v in snapshot.extra.items():
            if k == "rng":
                self.rng.bit_generator.state = v.item()
            else:
                getattr(self, k)[...] = v
        self.sim.forward()

    def step(self, actions: Any) -> StepResult:
        """Advance every world by one control step (``substeps`` MuJoCo steps)."""
        u = self._validate(actions)
        u[self.pinned] = 0.0
        self._apply_actions(u)
        pins = self.pinned.any()
        if not pins and not self._substep_hooks:
            self.sim.step(nstep=self.substeps)    # one C call; same result as substep-wise calls
        else:
            for k in range(self.substeps):
                self._substep(k)
                self.sim.step()
                if pins:
                    self._hold_pins()
                self._after_substep(k)
        self._check_physics()
        self.t += 1
        state = self.state()
        return StepResult(state=state, obs=self.observations(state), reward=self._reward(),
                          terminated=self._terminated(), truncated=self.t >= self.max_steps)

    # ------------------------------------------------------------------ internals
    def _forward(self, ids: np.ndarray) -> None:
        if self.pinned[ids].any():
            self._hold_pins()
        self.sim.forward(ids)
        self._after_placement(ids)

    def _hold_pins(self) -> None:
        b, a = np.nonzero(self.pinned)
        self.qpos[b[:, None], self._qx[a]] = self.pin_pos[b, a]
        self.qvel[b[:, None], self._vx[a]] = 0.0

    def _check_agent(self, agent: int) -> None:
        if not 0 <= agent < self.n_agents:
            raise IndexError(f"agent {agent} out of range (n_agents={self.n_agents})")

    def _validate(self, actions: Any) -> np.ndarray:
        u = np.array(actions, dtype=np.float64)
        want = (self.B, self.n_agents, self.action_dim)
        if u.shape != want:
            raise ActionError(f"actions: expected shape {want}, got {u.shape}")
        bad = ~np.isfinite(u) | (np.abs(u) > 1.0 + ACTION_TOL)
        if bad.any():
            b, i, k = (int(x) for x in np.argwhere(bad)[0])
            raise ActionError(f"actions[{b}] agent{i}.{self.action_labels[k]} = {float(u[b, i, k])}: "
                              f"must be finite and in [-1, 1]")
        return np.clip(u, -1.0, 1.0)

    def _check_physics(self) -> None:
        warn = self.sim.warning[..., 0]
        if np.array_equal(warn, self._warn) and np.isfinite(self.sim.state).all():
            return                                    # the common case, in two cheap reductions
        new = np.nonzero((warn > self._warn).any(axis=1))[0]
        self._warn = warn.copy()
        finite = np.isfinite(self.sim.state).all(axis=1)
        bad = sorted(set(new.tolist()) | set(np.nonzero(~finite)[0].tolist()))
        if bad:
            kinds = [mujoco.mjtWarning(k).name for k in np.nonzero((warn[bad] > 0).any(axis=0))[0]]
            raise PhysicsError(f"{self.name}: physics blew up in worlds {bad[:10]} "
                               f"(MuJoCo warnings {kinds or 'none'}, non-finite state: {not finite.all()})", bad)


def mask_missing(values: np.ndarray) -> np.ndarray:
    """Policy-ready copy: entries equal to MISSING become 0."""
    return np.where(values == MISSING, 0.0, values)
