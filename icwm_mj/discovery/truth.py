"""The ground-truth causal graph of an env, measured from the simulator by intervention.

For each sampled state s_t and action a_t: step once unperturbed, then, for each input variable
(every state variable and every action component), intervene on it, step again from the same
snapshot, and mark the next-state variables that changed by more than ``atol`` (physics here is
deterministic, so a change is caused by the intervention; ``atol`` = 1e-9 against ``delta`` =
1e-3 counts a response whose one-step gain is below 1e-6 as none). Continuous inputs are shifted
by ``delta``; discrete ones are switched across their threshold: a door state is flipped
(open <-> closed) and a threshold action (``interact``, from the env's settings) is set to the
other side of 0.

Each edge (input i -> output j) keeps the **fraction** of sampled states in which it acted, over
all states and over the *free-motion* states alone (no MuJoCo constraint active before or after the
step: no contact, no wall, no joint limit), so the graph is also stratified by regime:
``free_typical`` holds the edges of free motion, ``contact_only`` the ones that are typical only
where something touches (a wall, the other agent) and are neither required nor an error.
``typical`` (fraction >= 0.5) is what graphs are scored against; ``possible`` (fraction > 0) is
kept beside it. Each edge also keeps in how many states it acted at all (a response above
``atol`` and at least a tenth of the resolution: ``counts_any``), so a mechanism that acts in
most states but never reaches the resolution (``sub_resolution``: two_door's ``turn -> yaw``,
the torque turning the heading within the step in every state by 0.3-0.45 sd of its one-step
change, under the 0.5 tolerance) is told apart from an input that never acts. States are drawn
from the training distribution by default: B worlds run the env's default expert in the
σ-mixture, each world with its own σ from the training and evaluation strengths (0, 0.01, 0.25,
0.5, 0.75, 0.9, 0.99), so contacts, door openings and goal approaches appear as often as the
datasets show them; ``sampler(sim, rng)`` replaces that with set states and uniform actions.

The discovery view's heading angles (two_door's ``agent{i}.yaw`` = atan2(sin, cos)) are inputs
and outputs of their own: intervened by rotating the yaw joint by ``delta``, their response the
wrapped change of the angle, their spread the circular sd.

Variables without a physical counterpart of their own (lidar rays, relative separation) are
functions of positions: intervening on the observation alone changes nothing, so they have no
outgoing edges. Under ``partial`` observation an input that is MISSING at t, or an output MISSING
at t+1, contributes no sample to that entry (its fraction is over the samples where both are
observed); under ``noisy`` observation the graph is that of the noiseless state (the noise is
exogenous).

:func:`ground_truth_graph` caches its result under ``data/cache/ground_truth`` (or
``$ICWM_CACHE/ground_truth``), keyed by every argument, the expert's id and the code version.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import circstd
from tqdm.auto import tqdm

from icwm_mj.collect.mixture import SigmaMixture
from icwm_mj.discovery.view import discovery_view
from icwm_mj.envs.core import Sim
from icwm_mj.envs.registry import make
from icwm_mj.envs.schema import MISSING
from icwm_mj.io import atomic_write_text

__all__ = ["CausalGraph", "ground_truth_graph", "STATE_SIGMAS", "TYPICAL", "VERSION"]

VERSION = 7          # bump when the measurement changes (invalidates caches)
TYPICAL = 0.5        # an edge is typical if it acts in at least this fraction of states
STATE_SIGMAS = (0.0, 0.01, 0.25, 0.5, 0.75, 0.9, 0.99)
"""σ of the worlds that draw the states: the training strengths and the evaluation sets'."""


@dataclass(frozen=True)
class CausalGraph:
    """A lagged graph measured by intervention: input i at t -> output j at t+1.

    Attributes:
        inputs: names of the inputs (state variables, then action components).
        outputs: names of the next-state variables.
        counts: (n_in, n_out) int, in how many sampled states the edge acted.
        valid: (n_in, n_out) int, in how many sampled states the entry was measured (both ends
            observed, the input intervenable).
        n_samples: number of sampled states.
        meta: env, obs mode, layout hash, seed, delta, atol, sampler, ...
        counts_free, valid_free: the same as ``counts`` / ``valid`` over the free-motion states only
            (None for a graph measured before the stratification).
        counts_any: (n_in, n_out) int, in how many sampled states the edge acted at all (a response
            above ``atol`` and a tenth of the resolution; None for a graph measured before version 6).
    """

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    counts: np.ndarray
    valid: np.ndarray
    n_samples: int
    meta: dict[str, Any]
    counts_free: np.ndarray | None = None
    valid_free: np.ndarray | None = None
    counts_any: np.ndarray | None = None

    @property
    def fractions(self) -> np.ndarray:
        """(n_in, n_out) float: share of the measured states in which the edge acted."""
        return self.counts / np.maximum(self.valid, 1)

    @property
    def typical(self) -> np.ndarray:
        """(n_in, n_out) bool: the edge acts in at least half of the states (scoring default)."""
        return (self.fractions >= TYPICAL) & (self.counts > 0)

    @property
    def possible(self) -> np.ndarray:
        """(n_in, n_out) bool: the edge acted in some sampled state."""
        return self.counts > 0

    @property
    def free_typical(self) -> np.ndarray:
        """(n_in, n_out) bool: typical among the free-motion states (no contact, wall or limit)."""
        if self.counts_free is None:
            raise ValueError("ground truth: measured without the regime stratification (version < 5)")
        return (self.counts_free / np.maximum(self.valid_free, 1) >= TYPICAL) & (self.counts_free > 0)

    @property
    def contact_only(self) -> np.ndarray:
        """(n_in, n_out) bool: typical among the constrained states (contact, wall, joint limit) but not
        among the free ones: a real mechanism of a minority regime."""
        c = self.counts - self.counts_free
        v = self.valid - self.valid_free
        return (c / np.maximum(v, 1) >= TYPICAL) & (c > 0) & ~self.free_typical

    @property
    def sub_resolution(self) -> np.ndarray:
        """(n_in, n_out) bool: the edge acts at all (``counts_any``) in at least half of the
        states where it is measured, but in none by the resolution: a typical mechanism under the
        tolerance, neither required nor absent. One that acts in fewer states (a rare contact) stays
        absent. All False for a graph measured before version 6."""
        if self.counts_any is None:
            return np.zeros(self.counts.shape, bool)
        return (self.counts_any >= TYPICAL * np.maximum(self.valid, 1)) & (self.counts == 0)

    @property
    def adjacency(self) -> np.ndarray:
        """Alias of :attr:`typical`."""
        return self.typical

    def _ix(self, inputs: Sequence[str] | None, outputs: Sequence[str] | None) -> tuple[list[int], list[int]]:
        pi = {n: k for k, n in enumerate(self.inputs)}
        po = {n: k for k, n in enumerate(self.outputs)}
        ins = list(self.inputs) if inputs is None else list(inputs)
        outs = list(self.outputs) if outputs is None else list(outputs)
        bad = [n for n in ins if n not in pi] + [n for n in outs if n not in po]
        if bad:
            raise KeyError(f"ground truth has no variables {bad}")
        return [pi[n] for n in ins], [po[n] for n in outs]

    def sub(self, matrix: str = "typical", inputs: Sequence[str] | None = None,
            outputs: Sequence[str] | None = None) -> np.ndarray:
        """``typical`` / ``possible`` / ``fractions`` / ``free_typical`` / ``contact_only`` /
        ``sub_resolution`` restricted to named inputs x outputs."""
        if matrix not in ("typical", "possible", "fractions", "free_typical", "contact_only", "sub_resolution"):
            raise ValueError(f"matrix: expected typical, possible, fractions, free_typical, contact_only or "
                             f"sub_resolution, got {matrix!r}")
        r, c = self._ix(inputs, outputs)
        return getattr(self, matrix)[np.ix_(r, c)]

    def parents(self, output: str, *, which: str = "typical") -> list[str]:
        j = self.outputs.index(output)
        m = getattr(self, which)
        return [self.inputs[i] for i in np.nonzero(m[:, j])[0]]

    def children(self, input_name: str, *, which: str = "typical") -> list[str]:
        i = self.inputs.index(input_name)
        m = getattr(self, which)
        return [self.outputs[j] for j in np.nonzero(m[i])[0]]

    def to_json(self) -> str:
        return json.dumps({"format": "icwm-mj/ground-truth", "version": VERSION,
                           "inputs": list(self.inputs), "outputs": list(self.outputs),
                           "counts": self.counts.tolist(), "valid": self.valid.tolist(),
                           "n_samples": self.n_samples, "meta": self.meta,
                           **({} if self.counts_free is None else {"counts_free": self.counts_free.tolist(),
                                                                   "valid_free": self.valid_free.tolist()}),
                           **({} if self.counts_any is None else {"counts_any": self.counts_any.tolist()})},
                          indent=None)

    def save(self, path: str | os.PathLike) -> Path:
        return atomic_write_text(path, self.to_json())

    @classmethod
    def load(cls, path: str | os.PathLike) -> CausalGraph:
        d = json.loads(Path(path).read_text())
        for key in ("inputs", "outputs", "counts", "n_samples", "meta"):
            if key not in d:
                raise ValueError(f"{path}: ground-truth file lacks field {key!r}")
        counts = np.asarray(d["counts"], dtype=np.int64)
        valid = np.asarray(d["valid"], dtype=np.int64) if "valid" in d else np.full_like(counts, d["n_samples"])
        extra = {k: np.asarray(d[k], dtype=np.int64) for k in ("counts_free", "valid_free", "counts_any") if k in d}
        return cls(tuple(d["inputs"]), tuple(d["outputs"]), counts, valid, int(d["n_samples"]), d["meta"],
                   extra.get("counts_free"), extra.get("valid_free"), extra.get("counts_any"))


class _MixtureStates:
    """Worlds running the env's default expert in the collection's σ-mixture
    (:class:`icwm_mj.collect.mixture.SigmaMixture`, uniform ζ), one σ per world."""

    def __init__(self, sim: Sim, rng: np.random.Generator, sigmas: Sequence[float], expert: Any):
        self.sim = sim
        self.mixture = SigmaMixture(expert, np.resize(np.asarray(sigmas, float), sim.B), rng)
        self.state = sim.reset()

    def actions(self) -> np.ndarray:
        return self.mixture(self.sim.observations(self.state), self.sim)[0]

    def step(self, u: np.ndarray) -> None:
        r = self.sim.step(u)
        self.state = r.state
        done = np.nonzero(r.terminated | r.truncated)[0]
        if done.size:
            self.sim.reset(done)
            self.state = self.sim.state()

    def roll(self, steps: int) -> None:
        for _ in range(steps):
            self.step(self.actions())


def _cache_path(key: dict[str, Any]) -> Path:
    root = Path(os.environ.get("ICWM_CACHE", "data/cache")) / "ground_truth"
    digest = hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()[:20]
    return root / f"{key['env']}-{key['obs']}-n{key['n_agents']}-{digest}.json"


def ground_truth_graph(env: str, *, obs: str = "full", n_agents: int | None = None, layout: Any = None,
                       n_states: int = 4096, n_worlds: int = 256, rounds: int | None = None,
                       warmup: int = 20, burnin: int = 60, delta: float = 1e-3, atol: float = 1e-9,
                       seed: int = 0, progress: bool = True, expert: Any = None,
                       sigmas: Sequence[float] = STATE_SIGMAS,
                       sampler: Callable[[Sim, np.random.Generator], None] | None = None,
                       resolution: float | None = None, cache: bool | None = None) -> CausalGraph:
    """Measure the graph of ``env`` over ``n_worlds * rounds`` sampled states.

    ``rounds`` defaults to ``ceil(n_states / n_worlds)``. With the default sampler the worlds
    first run ``burnin`` steps, then ``warmup`` steps between rounds (finished worlds reset);
    ``sampler(sim, rng)``, if given, sets the states each round instead (actions then uniform in
    [-0.9, 0.9]). ``expert`` defaults to the env's default expert. ``cache`` (default: on
    unless ``sampler`` or ``layout`` is given) reuses a stored result of the same arguments.
    """
    from icwm_mj.settings import settings_for

    rounds = int(np.ceil(n_states / n_worlds)) if rounds is None else int(rounds)
    thresholds = settings_for(env).discovery.threshold_actions
    if resolution is None:
        resolution = settings_for(env).discovery.truth_resolution
    if cache is None:
        cache = sampler is None and layout is None
    sim = make(env, layout=layout, obs=obs, n_agents=n_agents, batch=n_worlds, seed=seed)
    if sampler is None and expert is None:
        from icwm_mj.experts import load_expert
        expert = load_expert(env, n_agents=sim.n_agents, obs=obs)
    expert_id = None if sampler is not None else getattr(expert, "id", type(expert).__name__)
    key = {"version": VERSION, "expert": expert_id, "env": env, "obs": obs, "n_agents": sim.n_agents,
           "layout_hash": sim.layout.hash, "n_worlds": n_worlds, "rounds": rounds, "warmup": warmup,
           "burnin": burnin, "delta": delta, "atol": atol, "seed": seed, "sigmas": list(sigmas),
           "thresholds": list(thresholds), "resolution": resolution}
    path = _cache_path(key) if cache else None
    if path is not None and path.exists():
        try:
            return CausalGraph.load(path)
        except (ValueError, KeyError, json.JSONDecodeError):
            pass
    rng = np.random.default_rng(seed + 1)
    # the discovery view's heading angles are measured as variables of their own: intervened by
    # rotating the joint, their response the wrapped change of atan2(sin, cos)
    angles = discovery_view(sim.schema, sim.action_schema).angles
    pairs = [(sim.schema.names.index(c), sim.schema.names.index(s)) for c, s in angles.values()]
    n_raw = len(sim.schema)
    names_out = sim.schema.names + tuple(angles)
    names_in = names_out + sim.action_schema.names
    n_s, n_in = len(names_out), len(names_in)
    is_angle = np.arange(n_s) >= n_raw

    def with_angles(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x] + [np.arctan2(x[:, s], x[:, c])[:, None] for c, s in pairs], axis=1)

    def change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        d = a - b
        d[:, is_angle] = (d[:, is_angle] + np.pi) % (2 * np.pi) - np.pi
        return d

    def missing(state: np.ndarray) -> np.ndarray:
        m = state == MISSING
        return np.concatenate([m] + [m[:, c:c + 1] | m[:, s:s + 1] for c, s in pairs], axis=1)

    shape = (sim.B, sim.n_agents, sim.action_dim)
    thr_cols = {k for k, lab in enumerate(sim.action_labels) if lab in thresholds}
    switched = np.array([k < n_raw and sim.schema.vars[k].tag == "door" for k in range(n_in)])
    for k in range(n_s, n_in):
        switched[k] = (k - n_s) % sim.action_dim in thr_cols
    source = None
    if sampler is None:
        source = _MixtureStates(sim, rng, sigmas, expert)
        source.roll(burnin)

    def next_state(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        sim.step(u)
        return with_angles(sim.true_state()), missing(sim.state())

    resp = np.zeros((rounds, n_in, sim.B, n_s))          # |out - base|, NaN where not measured
    unconstrained = np.zeros((rounds, sim.B), bool)      # no constraint active before or after the step
    nefc = sim.sim.bind("nefc")
    before, after, acts = [], [], []
    for r in tqdm(range(rounds), desc=f"ground truth {env}/{obs}", disable=not progress):
        if source is None:
            sampler(sim, rng)
            u = rng.uniform(-1, 1, shape) * 0.9
        else:
            source.roll(warmup)
            u = source.actions()
        snap = sim.get_state()
        s0 = with_angles(sim.true_state())
        observed_in = np.concatenate([~missing(sim.state()), np.ones((sim.B, n_in - n_s), bool)], axis=1)
        free_before = np.asarray(nefc).reshape(sim.B) == 0
        base, missing_out = next_state(u)
        unconstrained[r] = free_before & (np.asarray(nefc).reshape(sim.B) == 0)
        before.append(s0)
        after.append(base)
        acts.append(u.reshape(sim.B, -1).copy())
        resp[r] = np.nan
        for k, name in enumerate(names_in):
            sim.set_state(snap)
            u_k = u
            if k < n_s:
                if not sim.intervene(name, delta):
                    continue
            else:
                a, c = divmod(k - n_s, sim.action_dim)
                u_k = u.copy()
                if c in thr_cols:          # switch across the threshold 0
                    u_k[:, a, c] = np.where(u[:, a, c] > 0, -1.0, 1.0)
                else:                      # shift inward so the action stays in [-1, 1]
                    u_k[:, a, c] = np.where(u[:, a, c] + delta <= 1.0, u[:, a, c] + delta, u[:, a, c] - delta)
            out, _ = next_state(u_k)
            measured = ~missing_out & observed_in[:, k:k + 1]
            resp[r, k] = np.where(measured, np.abs(change(out, base)), np.nan)
        sim.set_state(snap)
        if source is None:
            sim.step(u)
        else:
            source.step(u)
    # standardised response: a one-sd change of a continuous input (|Δout| / δ · sd(in)), or the
    # switch of a discrete one (|Δout|), in units of the output's one-step change sd(s_{t+1} - s_t)
    # (an angle's spread is its circular sd)
    s0, s1, ua = (np.concatenate(x) for x in (before, after, acts))
    sd_state = s0.std(axis=0)
    sd_state[is_angle] = circstd(s0[:, is_angle], axis=0, low=-np.pi, high=np.pi)
    sd_in = np.concatenate([sd_state, ua.std(axis=0)])
    sd_step = change(s1, s0).std(axis=0)
    scale = np.where(switched, 1.0, sd_in / delta)[:, None] / np.where(sd_step > 0, sd_step, np.inf)[None, :]
    with np.errstate(invalid="ignore", divide="ignore"):
        measured = ~np.isnan(resp)
        acted = measured & (resp > atol)
        any_act = acted
        if resolution:
            # inputs or outputs without spread in the sample (set states) keep the atol rule only
            free = ((sd_in == 0) & ~switched)[:, None] | (sd_step == 0)[None, :]
            std_resp = resp * scale[None, :, None, :]
            # "acts at all": a tenth of the resolution at least, so the solver's numerical
            # cross-talk (give_way's vy -> x, responses of ~1e-9) does not count as a mechanism
            any_act = acted & ((std_resp >= resolution / 10) | free[None, :, None, :])
            acted &= (std_resp >= resolution) | free[None, :, None, :]
    counts = acted.sum(axis=(0, 2)).astype(np.int64)
    counts_any = any_act.sum(axis=(0, 2)).astype(np.int64)
    valid = measured.sum(axis=(0, 2)).astype(np.int64)
    f = unconstrained[:, None, :, None]
    counts_free = (acted & f).sum(axis=(0, 2)).astype(np.int64)
    valid_free = (measured & f).sum(axis=(0, 2)).astype(np.int64)
    gain = np.where(acted, resp, 0.0).sum(axis=(0, 2)) / np.maximum(counts, 1)
    meta = {**key, "sampler": "sigma-mixture" if source is not None else
            getattr(sampler, "__name__", "custom"), "typical_threshold": TYPICAL,
            "mean_response": gain.tolist(), "sd_input": sd_in.tolist(), "sd_step": sd_step.tolist(),
            "free_share": float(unconstrained.mean())}
    graph = CausalGraph(names_in, names_out, counts, valid, n_worlds * rounds, meta, counts_free, valid_free,
                        counts_any)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        graph.save(path)
    return graph
