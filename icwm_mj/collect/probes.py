"""Grid probes for the error-density maps (paper, Appendix "World-Model Spatial Error Density").

One agent is pinned on its goal (two_door: in front of the goal door, the blue one); the swept agent is placed
at rest at every reachable cell of ``Layout.reachable_grid(resolution)`` and every agent takes uniform random
actions (the pinned one's are zero: it is held). Each cell gets exactly ``per_cell`` transitions, recorded as
``per_cell`` one-step episodes starting at the cell centre, so every transition's state lies in
its cell and coverage is equal everywhere. One dataset per choice of pinned agent.

The configuration is fixed across cells: the goals (and, with more than two agents, the start
positions of the agents neither pinned nor swept) come from one seeded reset. Cells where the
swept agent would overlap the pinned or another fixed agent (centre distance < 2 r) cannot be
occupied and are left out, as are cells inside a door closed at the start (two_door); the manifest lists the
cells used and the number left out.
Episode ``e`` starts in cell ``cells[e // per_cell]``.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from icwm_mj.collect.datasets import derive_seeds
from icwm_mj.collect.mixture import FixedActionOverride, UniformRandom
from icwm_mj.collect.rollout import rollout
from icwm_mj.collect.storage import Dataset, DatasetFileError, read_dataset_manifest, save_dataset, verify_file
from icwm_mj.envs.core import Sim
from icwm_mj.envs.registry import make, resolve_layout
from icwm_mj.scenes.layout import Layout
from icwm_mj.settings import check_args, settings_for

# per env (icwm_mj.settings): probe_per_cell (the paper's 200 for two_door, 100 otherwise) and
# probe_resolution (grid cell size in m; two_door: the cells of its 13 x 6 room grid)


@dataclass(frozen=True)
class ProbeSpec:
    """One probe dataset.

    Attributes:
        env, obs, n_agents: as for :class:`~icwm_mj.collect.datasets.CollectSpec`.
        pinned: the agent held on its goal.
        sweep: the agent placed at every cell (None: ``(pinned + 1) % n``).
        per_cell: transitions per cell (None: the env's ``probe_per_cell``, the paper's 200 for
            two_door, 100 otherwise).
        resolution: grid cell size (None: the env's ``probe_resolution``).
        seed: base seed.
        batch: worlds stepped together.
    """

    env: str
    pinned: int = 0
    obs: str = "full"
    n_agents: int | None = None
    sweep: int | None = None
    per_cell: int | None = None
    resolution: float | None = None
    seed: int = 0
    batch: int = 256

    def __post_init__(self) -> None:
        record = check_args(self.env)
        n = self.n_agents if self.n_agents is not None else record.default_agents
        sweep = (self.pinned + 1) % n if self.sweep is None else self.sweep
        if not 0 <= self.pinned < n or not 0 <= sweep < n or sweep == self.pinned:
            raise ValueError(f"pinned={self.pinned}, sweep={self.sweep}: need two different agents in 0..{n - 1}")
        per_cell = self.per_cell if self.per_cell is not None else record.probe_per_cell
        if not isinstance(per_cell, int) or per_cell < 1:
            raise ValueError(f"per_cell must be a positive integer, got {self.per_cell!r}")
        if self.resolution is not None and not self.resolution > 0:
            raise ValueError(f"resolution must be positive, got {self.resolution!r}")
        object.__setattr__(self, "sweep", sweep)
        object.__setattr__(self, "per_cell", per_cell)

    @property
    def stem(self) -> str:
        return f"probe-pin{self.pinned}"


def probe_resolution(layout: Layout) -> float:
    """The env's probe cell size; two_door: its room width over 13 (the paper's 13 x 6 grid)."""
    res = settings_for(layout.env).probe_resolution
    if res is not None:
        return res
    (x0, _), (x1, _) = layout.bounds.lo, layout.bounds.hi
    return (x1 - x0) / 13.0


def _fixed_configuration(sim: Sim) -> tuple[np.ndarray, np.ndarray]:
    """Goals (n, 2) ((0, 2) for two_door) and positions (n, 2) of world 0 after one seeded reset."""
    sim.reset()
    return sim.goals()[0].copy(), sim.positions()[0].copy()


def pin_position(sim: Sim, agent: int, goals: np.ndarray) -> np.ndarray:
    """Where the pinned agent is held: on its goal; in two_door (no goals) in the cell in front
    of the goal (blue) door on the middle-room side."""
    if len(goals):
        return goals[agent]
    blue = sim.doors[1]
    cx, cy = blue.center
    if blue.open_axis == "y":        # a door in a vertical wall: the middle room lies to its west
        return np.array([blue.lo[0] - (blue.hi[0] - blue.lo[0]) / 2, cy])
    return np.array([cx, blue.lo[1] - (blue.hi[1] - blue.lo[1]) / 2])


def _closed_door_cells(sim: Sim, centres: np.ndarray) -> np.ndarray:
    """(k,) bool: an agent at the centre would overlap a door that is closed at the start."""
    hit = np.zeros(len(centres), bool)
    r = sim.layout.agent_radius
    for d, is_open in zip(getattr(sim, "doors", ()), sim.door_open[0] if hasattr(sim, "door_open") else ()):
        if is_open:
            continue
        dx = np.maximum(np.maximum(d.lo[0] - centres[:, 0], centres[:, 0] - d.hi[0]), 0.0)
        dy = np.maximum(np.maximum(d.lo[1] - centres[:, 1], centres[:, 1] - d.hi[1]), 0.0)
        hit |= np.hypot(dx, dy) < r
    return hit


def probe_cells(layout: Layout, resolution: float,
                blocked: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """Cells ``(k, 2)`` as (iy, ix), their centres ``(k, 2)`` as (x, y), the grid flag array and the
    number of reachable cells left out because an agent at ``blocked`` (m, 2) occupies them."""
    xs, ys, reach = layout.reachable_grid(resolution)
    cells = np.argwhere(reach)
    centres = np.stack([xs[cells[:, 1]], ys[cells[:, 0]]], axis=1)
    free = np.ones(len(cells), bool)
    for p in blocked:
        free &= np.hypot(*(centres - p).T) >= 2 * layout.agent_radius
    return cells[free], centres[free], reach, int((~free).sum())


def collect_probe(spec: ProbeSpec, *, layout: Layout | str | None = None, progress: bool = True) -> Dataset:
    """Collect the grid probe of ``spec`` (not saved)."""
    lay = resolve_layout(spec.env, layout, spec.n_agents)
    env_seed, policy_seed = derive_seeds(spec.seed,
                                         f"{spec.env}/n{lay.n_agents}/{spec.obs}/probe/{spec.pinned}-{spec.sweep}")
    sim = make(spec.env, layout=lay, obs=spec.obs, batch=spec.batch, seed=env_seed)
    res = spec.resolution if spec.resolution is not None else probe_resolution(lay)
    goals, positions = _fixed_configuration(sim)
    others = [i for i in range(sim.n_agents) if i not in (spec.pinned, spec.sweep)]
    held = pin_position(sim, spec.pinned, goals)
    blocked = np.concatenate([held[None], positions[others]])
    cells, centres, reach, left_out = probe_cells(lay, res, blocked)
    in_door = _closed_door_cells(sim, centres)
    cells, centres, left_out = cells[~in_door], centres[~in_door], left_out + int(in_door.sum())
    if len(cells) == 0:
        raise ValueError(f"{spec.env}: no reachable probe cell at resolution {res}")
    starts = np.repeat(centres, spec.per_cell, axis=0)
    cursor = {"next": 0}

    def start(s: Sim, ids: np.ndarray) -> None:
        at = starts[cursor["next"]:cursor["next"] + len(ids)]
        cursor["next"] += len(ids)
        for i in range(len(goals)):
            s.set_goal(i, goals[i], ids=ids)
        for i in others:
            s.place(i, positions[i], velocity=(0.0, 0.0), ids=ids)
        s.pin(spec.pinned, held, ids=ids)
        s.place(spec.sweep, at, velocity=(0.0, 0.0), ids=ids)

    behaviour = FixedActionOverride(UniformRandom(np.random.default_rng(policy_seed)), (spec.pinned,),
                                    (0.0,) * sim.action_dim)
    eps = rollout(sim, behaviour, episodes=len(starts), max_steps=1, start=start, progress=progress,
                  desc=f"{spec.env} {spec.obs} {spec.stem}")
    manifest = {
        "env": spec.env, "kind": "probe", "obs_mode": spec.obs, "sigma": 1.0, "seed": spec.seed,
        "env_seed": env_seed, "policy_seed": policy_seed, "expert_id": None, "behaviour": behaviour.id,
        "layout_name": lay.name, "layout_hash": lay.hash, "layout": lay.to_dict(), "batch": spec.batch,
        "max_steps": 1, "config": {"spec": dataclasses.asdict(spec), "layout_hash": lay.hash},
        "probe": {"pinned": spec.pinned, "sweep": spec.sweep, "per_cell": spec.per_cell, "resolution": res,
                  "grid_shape": list(reach.shape), "cells": cells.tolist(), "centres": centres.tolist(),
                  "left_out_cells": left_out, "goals": goals.tolist(), "pin_position": held.tolist(),
                  "fixed_positions": positions.tolist()},
    }
    return Dataset(states=eps.states, obs=eps.obs, actions=eps.actions, rewards=eps.rewards,
                   terminated=eps.terminated, truncated=eps.truncated, random=eps.random,
                   offsets=eps.offsets, schema=sim.schema, action_schema=sim.action_schema, manifest=manifest)


def _finished(path: Path, config: dict) -> bool:
    """A verified probe file of this config is already at ``path`` (resume)."""
    try:
        manifest = read_dataset_manifest(path)
        if manifest.get("config") != config:
            return False
        verify_file(path, manifest)
    except DatasetFileError:
        return False
    return True


def collect_probes(env: str, out: str | Path, *, obs: str = "full", n_agents: int | None = None,
                   per_cell: int | None = None, coarsen: float = 1.0, seed: int = 0,
                   layout: Layout | str | None = None, progress: bool = True) -> list[Path]:
    """Both (or n) probe datasets of ``env``, one per pinned agent, saved under ``out``."""
    lay = resolve_layout(env, layout, n_agents)
    res = probe_resolution(lay) * coarsen
    paths = []
    for pinned in range(lay.n_agents):
        spec = ProbeSpec(env, pinned, obs, n_agents, per_cell=per_cell, resolution=res, seed=seed)
        path = Path(out) / f"{spec.stem}.arrow"
        if not _finished(path, {"spec": dataclasses.asdict(spec), "layout_hash": lay.hash}):
            save_dataset(collect_probe(spec, layout=lay, progress=progress), path)
        paths.append(path)
    return paths
