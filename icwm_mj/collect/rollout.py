"""Batched collection: B worlds step together; finished worlds restart with ``sim.reset(ids)``.

Episodes are numbered in the order they start. Two stopping rules:

- ``transitions=N``: new episodes start only while the started episodes hold fewer than N
  transitions; collection stops as soon as the earliest-started episodes that are all finished
  hold at least N. Those episodes are kept in start order and the last one is cut so the total is
  exactly N (its last kept transition is marked ``truncated``). Later episodes are dropped.
- ``episodes=K``: exactly K episodes are started and kept.

Everything is a function of the sim's seed, the behaviour's generator and B, so the same seeds
and batch size give the same episodes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from icwm_mj.collect.mixture import Behaviour
from icwm_mj.envs.core import Sim

StartHook = Callable[[Sim, np.ndarray], None]
"""Sets the start state of freshly reset worlds ``ids`` (place, set_goal, pin, doors)."""
Observer = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], None]
"""Sees each step's ``(states, actions, next_states, alive)`` (see :func:`rollout`)."""


@dataclass
class Episodes:
    """Collected episodes as flat frame arrays with offsets (see :class:`~icwm_mj.collect.storage.Dataset`)."""

    states: np.ndarray      # (F, n_state)
    obs: np.ndarray         # (F, n_agents, obs_dim)
    actions: np.ndarray     # (F, n_agents * action_dim), NaN on last frames
    rewards: np.ndarray     # (F, n_agents), NaN on last frames
    terminated: np.ndarray  # (F,)
    truncated: np.ndarray   # (F,)
    random: np.ndarray      # (F, n_agents)
    offsets: np.ndarray     # (E + 1,)


def rollout(sim: Sim, behaviour: Behaviour, *, transitions: int | None = None, episodes: int | None = None,
            max_steps: int | None = None, start: StartHook | None = None, progress: bool = True,
            desc: str = "collect", observer: Observer | None = None) -> Episodes:
    """Run ``behaviour`` in all worlds of ``sim`` until the stopping rule is met.

    ``max_steps`` cuts episodes at that many transitions (default and maximum: ``sim.max_steps``);
    a cut is marked ``truncated``. ``start`` runs after every reset on the reset worlds.
    ``observer(states, actions, next_states, alive)`` sees every step's transitions as they happen
    (``(B, n_state)``, ``(B, n_agents, action_dim)``, ``(B, n_state)`` before any reset, ``(B,)``
    bool: the worlds running an episode); a targeted ζ refits on them between its rounds.
    """
    if (transitions is None) == (episodes is None):
        raise ValueError("give exactly one of transitions= and episodes=")
    for name, value in (("transitions", transitions), ("episodes", episodes), ("max_steps", max_steps)):
        if value is not None and (isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1):
            raise ValueError(f"{name} must be a positive integer, got {value!r}")
    horizon = sim.max_steps if max_steps is None else int(max_steps)
    if horizon > sim.max_steps:
        raise ValueError(f"max_steps={max_steps} exceeds the env's episode limit {sim.max_steps}")
    B = sim.B
    world_ep = np.full(B, -1)                # episode index running in each world (-1 idle)
    world_len = np.zeros(B, np.int64)        # transitions so far in that episode
    ep_world: list[int] = []                 # per episode: its world, first global step, length
    ep_first: list[int] = []
    ep_len: list[int] = []
    ep_last: dict[int, tuple[np.ndarray, np.ndarray]] = {}   # episode -> (final state, final obs)
    frames: dict[str, list[np.ndarray]] = {k: [] for k in
                                           ("states", "obs", "actions", "rewards", "terminated", "truncated", "random")}
    finished_total = 0
    started_needed = transitions if transitions is not None else episodes
    bar = tqdm(total=started_needed, desc=desc, unit="tr" if transitions else "ep", disable=not progress,
               leave=False, dynamic_ncols=True)

    def begin(ids: np.ndarray, state: np.ndarray, g: int) -> None:
        """Start new episodes in those of worlds ``ids`` the target still needs; write their start rows."""
        chosen = []
        for b in ids:
            if episodes is not None:
                ok = len(ep_world) + len(chosen) < episodes
            else:
                ok = finished_total + int(world_len[world_ep >= 0].sum()) < transitions
            if ok:
                chosen.append(int(b))
        if not chosen:
            return
        ids = np.asarray(chosen, dtype=np.int64)
        new = sim.reset(ids)
        if start is not None:
            start(sim, ids)
            new = sim.state()
        state[ids] = new[ids]
        for b in chosen:
            world_ep[b] = len(ep_world)
            world_len[b] = 0
            ep_world.append(b)
            ep_first.append(g)
            ep_len.append(0)

    state = sim.state()
    begin(np.arange(B), state, 0)
    g = 0
    while True:
        obs = sim.observations(state)
        if getattr(behaviour, "needs_state", False):   # a state-dependent ζ: the state the data records
            actions, random = behaviour(obs, sim, state=state)
        else:
            actions, random = behaviour(obs, sim)
        res = sim.step(actions)
        if observer is not None:
            observer(state, actions, res.state, world_ep >= 0)
        world_len[world_ep >= 0] += 1
        ended = (world_ep >= 0) & (res.terminated | res.truncated | (world_len >= horizon))
        frames["states"].append(state.copy())
        frames["obs"].append(obs.astype(np.float32))
        frames["actions"].append(actions.reshape(B, -1).astype(np.float64))
        frames["rewards"].append(res.reward.astype(np.float64))
        frames["terminated"].append(res.terminated.copy())
        frames["truncated"].append(res.truncated | (ended & ~res.terminated))
        frames["random"].append(random.copy())
        state = res.state.copy()
        done_ids = np.flatnonzero(ended)
        for b in done_ids:
            e = int(world_ep[b])
            ep_len[e] = int(world_len[b])
            ep_last[e] = (state[b].copy(), res.obs[b].astype(np.float32))
            finished_total += ep_len[e]
            world_ep[b] = -1
            world_len[b] = 0
        if done_ids.size:     # whole episodes overshoot the target: the bar stops at its total
            bar.update(min(finished_total if transitions else len(ep_last), started_needed) - bar.n)
        g += 1
        if _enough(ep_len, ep_last, transitions, episodes):
            break
        begin(done_ids, state, g)
    bar.close()
    return _assemble(frames, ep_world, ep_first, ep_len, ep_last, transitions, episodes)


def _enough(ep_len: list[int], ep_last: dict, transitions: int | None, episodes: int | None) -> bool:
    """Whether the earliest-started episodes, all finished, meet the target."""
    if episodes is not None:
        return len(ep_last) >= episodes and all(e in ep_last for e in range(episodes))
    total = 0
    for e in range(len(ep_len)):
        if e not in ep_last:
            return False
        total += ep_len[e]
        if total >= transitions:
            return True
    return False


def _assemble(frames: dict[str, list[np.ndarray]], ep_world: list[int], ep_first: list[int], ep_len: list[int],
              ep_last: dict, transitions: int | None, episodes: int | None) -> Episodes:
    stacked = {k: np.stack(v) for k, v in frames.items()}   # (G, B, ...)
    keep: list[tuple[int, int]] = []                        # (episode, transitions kept)
    if episodes is not None:
        keep = [(e, ep_len[e]) for e in range(episodes)]
    else:
        total = 0
        for e in range(len(ep_len)):
            n = min(ep_len[e], transitions - total)
            keep.append((e, n))
            total += n
            if total == transitions:
                break
    parts: dict[str, list[np.ndarray]] = {k: [] for k in stacked}
    offsets = [0]
    for e, n in keep:
        b, g0 = ep_world[e], ep_first[e]
        rows = slice(g0, g0 + n)
        cut = n < ep_len[e]
        final_state = stacked["states"][g0 + n, b] if cut else ep_last[e][0]
        final_obs = stacked["obs"][g0 + n, b] if cut else ep_last[e][1]
        parts["states"].append(np.concatenate([stacked["states"][rows, b], final_state[None]]))
        parts["obs"].append(np.concatenate([stacked["obs"][rows, b], final_obs[None]]))
        for k, pad in (("actions", np.nan), ("rewards", np.nan)):
            x = stacked[k][rows, b]
            parts[k].append(np.concatenate([x, np.full((1,) + x.shape[1:], pad)]))
        trunc = stacked["truncated"][rows, b].copy()
        if cut:
            trunc[-1] = True
        for k, x in (("terminated", stacked["terminated"][rows, b]), ("truncated", trunc),
                     ("random", stacked["random"][rows, b])):
            parts[k].append(np.concatenate([x, np.zeros((1,) + x.shape[1:], bool)]))
        offsets.append(offsets[-1] + n + 1)
    out = {k: np.concatenate(v) for k, v in parts.items()}
    return Episodes(offsets=np.asarray(offsets, np.int64), **out)
