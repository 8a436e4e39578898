"""The ground-truth causal graph of an env, measured from the simulator by intervention.

For many sampled states s_t and actions a_t: step once unperturbed, then, for each input variable
(every state variable and every action component), shift it by ``delta``, step again from the same
snapshot, and mark the next-state variables that changed. Edge (i -> j) is present if perturbing
input i changed output j in at least one sampled state. Physics here is deterministic, so any
change is caused by the perturbation: the test is exact inequality.

Variables without a physical counterpart of their own (lidar rays, relative separation) are
functions of positions: intervening on the observation alone changes nothing, so they have no
outgoing edges (their incoming edges show what they are computed from). Under ``partial``
observation an input that is MISSING at t, or an output MISSING at t+1, contributes no edge in
that sample; under ``noisy`` observation the graph is that of the noiseless state (the noise is
exogenous).
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm.auto import tqdm

from icwm_mj.envs.core import Sim
from icwm_mj.envs.registry import make
from icwm_mj.envs.schema import MISSING
from icwm_mj.io import atomic_write_text


@dataclass(frozen=True)
class CausalGraph:
    """A lagged graph: ``adjacency[i, j]`` is True if input i at t causes output j at t+1.

    Attributes:
        inputs: names of the inputs (state variables, then action components).
        outputs: names of the next-state variables.
        counts: (n_in, n_out) int, in how many sampled states the edge showed.
        n_samples: number of sampled states.
        meta: env, obs mode, layout hash, seed, delta.
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    counts: np.ndarray
    n_samples: int
    meta: dict[str, Any]

    @property
    def adjacency(self) -> np.ndarray:
        """(n_in, n_out) bool."""
        return self.counts > 0

    def parents(self, output: str) -> list[str]:
        j = self.outputs.index(output)
        return [self.inputs[i] for i in np.nonzero(self.adjacency[:, j])[0]]

    def children(self, input_name: str) -> list[str]:
        i = self.inputs.index(input_name)
        return [self.outputs[j] for j in np.nonzero(self.adjacency[i])[0]]

    def to_json(self) -> str:
        return json.dumps({"inputs": list(self.inputs), "outputs": list(self.outputs),
                           "counts": self.counts.tolist(), "n_samples": self.n_samples,
                           "meta": self.meta}, indent=1)

    def save(self, path: str | os.PathLike) -> Path:
        return atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike) -> CausalGraph:
        d = json.loads(Path(path).read_text())
        return cls(tuple(d["inputs"]), tuple(d["outputs"]), np.asarray(d["counts"], dtype=np.int64),
                   int(d["n_samples"]), d["meta"])


def ground_truth_graph(env: str, *, obs: str = "full", n_agents: int | None = None, layout: Any = None,
                       n_worlds: int = 64, rounds: int = 4, warmup: int = 15, delta: float = 1e-3,
                       seed: int = 0, progress: bool = False,
                       sampler: Callable[[Sim, np.random.Generator], None] | None = None) -> CausalGraph:
    """Measure the graph of ``env`` over ``n_worlds * rounds`` sampled states.

    States are sampled by rolling uniform random actions (``warmup`` steps between rounds, with
    finished worlds reset), or set by ``sampler(sim, rng)`` each round if given; each round
    perturbs every input once at the current states.
    """
    sim = make(env, layout=layout, obs=obs, n_agents=n_agents, batch=n_worlds, seed=seed)
    rng = np.random.default_rng(seed + 1)
    names_in = sim.schema.names + sim.action_schema.names
    n_s, n_in = len(sim.schema), len(names_in)
    counts = np.zeros((n_in, n_s), np.int64)
    shape = (sim.B, sim.n_agents, sim.action_dim)

    def roll(steps: int) -> None:
        for _ in range(steps):
            r = sim.step(rng.uniform(-1, 1, shape))
            done = np.nonzero(r.terminated | r.truncated)[0]
            if done.size:
                sim.reset(done)

    def next_state(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sim.step(u)
        return sim.true_state(), sim.state() == MISSING

    for _ in tqdm(range(rounds), desc=f"ground truth {env}/{obs}", disable=not progress):
        if sampler is None:
            roll(warmup)
        else:
            sampler(sim, rng)
        u = rng.uniform(-1, 1, shape) * 0.9       # room for +delta inside the action box
        snap = sim.get_state()
        missing_in = np.concatenate([sim.state() == MISSING, np.zeros((sim.B, n_in - n_s), bool)], axis=1)
        base, missing_out = next_state(u)
        for k, name in enumerate(names_in):
            sim.set_state(snap)
            u_k = u
            if k < n_s:
                if not sim.intervene(name, delta):
                    continue
            else:
                u_k = u.copy().reshape(sim.B, -1)
                u_k[:, k - n_s] += delta
                u_k = u_k.reshape(shape)
            out, _ = next_state(u_k)
            changed = (out != base) & ~missing_out & ~missing_in[:, k:k + 1]
            counts[k] += changed.sum(axis=0)
        sim.set_state(snap)
        sim.step(u)
    meta = {"env": env, "obs": obs, "n_agents": sim.n_agents, "layout_hash": sim.layout.hash,
            "seed": seed, "delta": delta, "n_worlds": n_worlds, "rounds": rounds, "warmup": warmup}
    return CausalGraph(names_in, sim.schema.names, counts, n_worlds * rounds, meta)
