"""Training datasets D^N_sigma and the held-out evaluation sets, with their profiles.

Cardinalities follow the paper's Appendix "Dataset Cardinality and Evaluation" (starred entries of
its sample-complexity table; ``paper-high`` the double-starred ones): each env's record in
:mod:`icwm_mj.settings` holds them (``cardinality``, ``cardinality_high``). Evaluation sets are the
paper's three 50-episode sets: biased-optimal (sigma = 0.5), random (sigma = 0.9) and adversarial
(the paper's start states, expert actions; in navigation half of the agents drive north-east).
"""

from __future__ import annotations

import dataclasses
import hashlib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from icwm_mj.collect.active import TARGETING_FIELDS, collect_targeted, resolve_targeting, round_sizes
from icwm_mj.collect.mixture import TARGETED, Behaviour, FixedActionOverride, SigmaMixture, Zeta, check_zeta
from icwm_mj.collect.rollout import StartHook, rollout
from icwm_mj.collect.storage import Dataset, DatasetFileError, load_dataset, read_dataset_manifest, save_dataset
from icwm_mj.envs.core import Sim
from icwm_mj.envs.registry import make, resolve_layout
from icwm_mj.experts.base import Expert
from icwm_mj.scenes.layout import Layout
from icwm_mj.settings import SETTINGS, check_args, settings_for

SIGMAS = (0.0, 0.01, 0.25, 0.5, 0.75, 0.99)
"""The paper's training strengths, plus sigma = 0 (pure expert) for FOCUS and BC-WM."""

EVAL_SIGMA = {"biased_optimal": 0.5, "random": 0.9, "adversarial": 0.0}
KINDS = ("train",) + tuple(EVAL_SIGMA)
NORTH_EAST = (1 / math.sqrt(2), 1 / math.sqrt(2))



def _cardinality_table(field: str) -> dict[tuple[str, int, str | None], int]:
    """(env, n_agents, obs) -> transitions over every env's record (``EnvSettings.<field>``);
    obs None = every observation mode."""
    return {(env, n, obs): count for env, s in SETTINGS.items() for (n, obs), count in getattr(s, field).items()}


@dataclass(frozen=True)
class Profile:
    """A named size preset.

    Attributes:
        name: ``smoke``, ``paper`` or ``paper-high``.
        cardinality: (env, n_agents, obs) -> transitions table (``None`` obs matches every mode);
            empty means ``transitions`` for every env.
        transitions: training transitions where ``cardinality`` is empty.
        eval_episodes: episodes per evaluation set.
        eval_max_steps: cut evaluation episodes at this many steps (None: the env's 500).
        probe_per_cell: grid-probe transitions per cell (None: paper's 200 two_door, 100 otherwise).
        probe_coarsen: multiply the env's probe grid resolution by this (smoke: coarser grids).
        batch: worlds stepped together.
    """

    name: str
    cardinality: dict[tuple[str, int, str | None], int] = dataclasses.field(default_factory=dict)
    transitions: int = 0
    eval_episodes: int = 50
    eval_max_steps: int | None = None
    probe_per_cell: int | None = None
    probe_coarsen: float = 1.0
    batch: int = 64

    def train_transitions(self, env: str, n_agents: int, obs: str) -> int:
        if not self.cardinality:
            return self.transitions
        for key in ((env, n_agents, obs), (env, n_agents, None)):
            if key in self.cardinality:
                return self.cardinality[key]
        raise ValueError(f"profile {self.name!r} has no cardinality for env={env!r}, n_agents={n_agents}, "
                         f"obs={obs!r} (has {sorted(self.cardinality)})")


PROFILES: dict[str, Profile] = {
    "smoke": Profile("smoke", transitions=2_000, eval_episodes=4, eval_max_steps=100, probe_per_cell=4,
                     probe_coarsen=2.0, batch=32),
    "paper": Profile("paper", cardinality=_cardinality_table("cardinality")),
    "paper-high": Profile("paper-high", cardinality=_cardinality_table("cardinality_high")),
}


@dataclass(frozen=True)
class CollectSpec:
    """Everything that determines one dataset file (written into its manifest as ``config``).

    Attributes:
        env: env name.
        kind: ``train`` or an evaluation set (``biased_optimal``, ``random``, ``adversarial``).
        obs: observation mode.
        n_agents: agent count (None: the env's default).
        sigma: interventional strength of the mixture.
        transitions: target transitions (train); exactly one of transitions / episodes.
        episodes: episode count (evaluation sets).
        max_steps: cut episodes at this many transitions (None: the env's limit).
        seed: base seed; the env's and the mixture's seeds are derived from it and the rest of the spec.
        batch: worlds stepped together (part of the data's identity: B changes the episodes).
        intervention, intervention_steps: the mixture's random-action process ζ and its time scale
            (:class:`icwm_mj.collect.mixture.Zeta`: ``uniform`` (the paper; steps 0), ``held``,
            ``ou``). At their defaults they are left out of :meth:`to_dict`, so every uniform
            dataset keeps the identity (seeds, cell key, manifest) it had before they existed.
            ``disagreement`` / ``cloud``: a targeted π_int (:mod:`icwm_mj.collect.active`; training
            sets only), with
        intervention_rounds, intervention_candidates, intervention_members, intervention_epochs:
            the targeted ζ's rounds (the first uniform), candidates M per step, ensemble members N
            and epochs per refit; 0 = :data:`icwm_mj.collect.active.DEFAULTS` (resolved here, so the
            dataset's identity holds the values used); must stay 0 for the other kinds, and are left
            out of :meth:`to_dict` there.
    """

    env: str
    kind: str = "train"
    obs: str = "full"
    n_agents: int | None = None
    sigma: float = 0.0
    transitions: int | None = None
    episodes: int | None = None
    max_steps: int | None = None
    seed: int = 0
    batch: int = 64
    intervention: str = "uniform"
    intervention_steps: float = 0
    intervention_rounds: int = 0
    intervention_candidates: int = 0
    intervention_members: int = 0
    intervention_epochs: int = 0

    def __post_init__(self) -> None:
        check_args(self.env)
        if self.kind not in KINDS:
            raise ValueError(f"kind {self.kind!r}: must be one of {KINDS}")
        check_args(self.env, self.obs, self.n_agents)
        if isinstance(self.sigma, bool) or not isinstance(self.sigma, (int, float)) or not 0 <= self.sigma <= 1:
            raise ValueError(f"sigma must be a number in [0, 1], got {self.sigma!r}")
        if (self.transitions is None) == (self.episodes is None):
            raise ValueError("give exactly one of transitions and episodes")
        if not isinstance(self.batch, int) or self.batch < 1:
            raise ValueError(f"batch must be a positive integer, got {self.batch!r}")
        object.__setattr__(self, "sigma", float(self.sigma))
        check_zeta(self.intervention, self.intervention_steps)
        resolved = resolve_targeting(self.intervention, *(getattr(self, f) for f in TARGETING_FIELDS))
        for f, v in zip(TARGETING_FIELDS, resolved):
            object.__setattr__(self, f, v)
        if self.intervention in TARGETED and self.kind != "train":
            raise ValueError(f"intervention: {self.intervention} ζ collects training sets only, kind is {self.kind!r}")
        if self.intervention in TARGETED:
            if self.transitions is None:
                raise ValueError(f"transitions: {self.intervention} ζ is collected in rounds of transitions")
            round_sizes(self.transitions, self.intervention_rounds)          # enough transitions per round

    def to_dict(self) -> dict[str, Any]:
        """The spec as a dict, the ζ fields only when not the paper's uniform ζ, the targeting
        fields only for a targeted ζ."""
        d = dataclasses.asdict(self)
        if self.intervention not in TARGETED:
            for f in TARGETING_FIELDS:
                del d[f]
        if self.intervention == "uniform":
            del d["intervention"], d["intervention_steps"]
        return d

    @property
    def zeta_tag(self) -> str:
        """``""`` for uniform ζ, else e.g. ``"/held5"`` or ``"/disagreement-r4m16n5e5"`` (seeds'
        purpose string, file stems)."""
        if self.intervention in TARGETED:
            return (f"/{self.intervention}-r{self.intervention_rounds}m{self.intervention_candidates}"
                    f"n{self.intervention_members}e{self.intervention_epochs}")
        return "" if self.intervention == "uniform" else f"/{self.intervention}{self.intervention_steps:g}"

    @property
    def agents(self) -> int:
        return self.n_agents if self.n_agents is not None else settings_for(self.env).default_agents

    @property
    def stem(self) -> str:
        """File stem, e.g. ``train-sigma0.50`` or ``adversarial``."""
        stem = f"train-sigma{self.sigma:.2f}" if self.kind == "train" else self.kind
        return stem + self.zeta_tag.replace("/", "-")


def derive_seeds(seed: int, purpose: str) -> tuple[int, int]:
    """(env seed, policy seed) from a base seed and a purpose string, via numpy SeedSequence."""
    key = int.from_bytes(hashlib.sha256(purpose.encode()).digest()[:8], "little")
    env_ss, pol_ss = np.random.SeedSequence([int(seed), key]).spawn(2)
    return int(env_ss.generate_state(1)[0]), int(pol_ss.generate_state(1)[0])


# ---------------------------------------------------------------------- adversarial starts
def adversarial_start(sim: Sim) -> StartHook:
    """The paper's adversarial start state of ``sim``'s env (Appendix "Evaluation Dataset
    Configuration"), as a hook applied to freshly reset worlds: the env's own
    :meth:`~icwm_mj.envs.core.Sim.adversarial_start`."""
    hook = type(sim).adversarial_start
    if hook is Sim.adversarial_start:
        raise ValueError(f"no adversarial start defined for env {sim.name!r}")
    return hook


# ---------------------------------------------------------------------- collection
def behaviour_for(spec: CollectSpec, expert: Expert, rng: np.random.Generator) -> Behaviour:
    """The behaviour policy of ``spec``: the sigma-mixture, plus the north-east override for the
    adversarial navigation set (agents 0 .. n//2 - 1). A targeted ζ is driven round by round by
    :func:`icwm_mj.collect.active.collect_targeted` instead."""
    if spec.intervention in TARGETED:
        raise ValueError(f"intervention: {spec.intervention} ζ is collected in rounds (collect_targeted)")
    mix = SigmaMixture(expert, spec.sigma, rng, Zeta(spec.intervention, spec.intervention_steps, rng))
    if spec.kind == "adversarial" and spec.env == "navigation":
        return FixedActionOverride(mix, tuple(range(spec.agents // 2)), NORTH_EAST)
    return mix


def _manifest_config(spec: CollectSpec, expert: Expert, layout: Layout) -> dict[str, Any]:
    return {"spec": spec.to_dict(), "expert_id": expert.id, "layout_hash": layout.hash}


def collect(spec: CollectSpec, expert: Expert, *, layout: Layout | str | None = None,
            progress: bool = True) -> Dataset:
    """Collect the dataset described by ``spec`` with ``expert`` in the loop (not saved)."""
    if expert.env != spec.env:
        raise ValueError(f"expert {expert.id!r} is for env {expert.env!r}, spec.env is {spec.env!r}")
    lay = resolve_layout(spec.env, layout, spec.n_agents)
    purpose = f"{spec.env}/n{lay.n_agents}/{spec.obs}/{spec.kind}/sigma={spec.sigma!r}{spec.zeta_tag}"
    env_seed, policy_seed = derive_seeds(spec.seed, purpose)
    sim = make(spec.env, layout=lay, obs=spec.obs, batch=spec.batch, seed=env_seed)
    targeting: dict[str, Any] = {}
    if spec.intervention in TARGETED:
        eps, behaviour, record = collect_targeted(spec, sim, expert, policy_seed, progress=progress,
                                                  desc=f"{spec.env} {spec.obs} {spec.stem}")
        targeting = {"intervention": record, "intervention_seconds": record["seconds"]}
    else:
        behaviour = behaviour_for(spec, expert, np.random.default_rng(policy_seed))
        start = adversarial_start(sim) if spec.kind == "adversarial" else None
        eps = rollout(sim, behaviour, transitions=spec.transitions, episodes=spec.episodes,
                      max_steps=spec.max_steps, start=start, progress=progress,
                      desc=f"{spec.env} {spec.obs} {spec.stem}")
    manifest = {
        "env": spec.env, "kind": spec.kind, "obs_mode": spec.obs, "sigma": spec.sigma,
        "seed": spec.seed, "env_seed": env_seed, "policy_seed": policy_seed,
        "expert_id": expert.id, "behaviour": behaviour.id, "layout_name": lay.name,
        "layout_hash": lay.hash, "layout": lay.to_dict(), "batch": spec.batch,
        "max_steps": spec.max_steps or sim.max_steps, "config": _manifest_config(spec, expert, lay),
        **targeting,
    }
    return Dataset(states=eps.states, obs=eps.obs, actions=eps.actions, rewards=eps.rewards,
                   terminated=eps.terminated, truncated=eps.truncated, random=eps.random,
                   offsets=eps.offsets, schema=sim.schema, action_schema=sim.action_schema,
                   manifest=manifest)


def collect_to(path: str | Path, spec: CollectSpec, expert: Expert, *, layout: Layout | str | None = None,
               progress: bool = True, overwrite: bool = False) -> Dataset:
    """Collect ``spec`` into ``path`` (``.arrow`` + ``.json``), or reuse it if a verified file made
    by the same spec, expert and layout is already there (resume at dataset granularity).

    A file from a different config at ``path`` is an error unless ``overwrite``.
    """
    path = Path(path)
    lay = resolve_layout(spec.env, layout, spec.n_agents)
    if path.with_suffix(".json").exists():
        try:
            existing = read_dataset_manifest(path)
        except DatasetFileError:
            existing = None                    # a broken manifest: collect again
        if existing is not None and existing.get("config") == _manifest_config(spec, expert, lay):
            try:
                return load_dataset(path)
            except DatasetFileError:
                pass                           # corrupt or truncated data file: collect again
        elif existing is not None and not overwrite:
            raise ValueError(f"{path}: holds a dataset of a different config ({existing.get('config')}); "
                             f"pass overwrite=True (CLI --overwrite) to replace it")
    ds = collect(spec, expert, layout=lay, progress=progress)
    manifest = save_dataset(ds, path)
    return dataclasses.replace(ds, manifest=manifest)


def train_specs(env: str, profile: Profile | str, *, obs: str = "full", n_agents: int | None = None,
                sigmas: tuple[float, ...] = SIGMAS, seed: int = 0) -> list[CollectSpec]:
    """The D^N_sigma specs of ``env`` under ``profile``, one per sigma."""
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    n = n_agents if n_agents is not None else check_args(env).default_agents
    count = prof.train_transitions(env, n, obs)
    return [CollectSpec(env, "train", obs, n_agents, s, transitions=count, seed=seed, batch=prof.batch)
            for s in sigmas]


def eval_specs(env: str, profile: Profile | str, *, obs: str = "full", n_agents: int | None = None,
               seed: int = 0) -> list[CollectSpec]:
    """The three held-out evaluation set specs (biased-optimal, random, adversarial)."""
    prof = PROFILES[profile] if isinstance(profile, str) else profile
    return [CollectSpec(env, kind, obs, n_agents, sigma, episodes=prof.eval_episodes,
                        max_steps=prof.eval_max_steps, seed=seed, batch=min(prof.batch, prof.eval_episodes))
            for kind, sigma in EVAL_SIGMA.items()]

