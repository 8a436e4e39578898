"""The per-env settings record: everything an env brings to later stages, one record per env.

Adding an env means adding its record to :data:`SETTINGS` (plus its scene defaults, its
:class:`~icwm_mj.envs.core.Sim` subclass and its scripted expert, named here by import path).
Every stage reads the record (:func:`settings_for`) and checks its arguments with
:func:`check_args`; nothing else keeps a per-env table.

This module is the lowest layer of the package (standard library only), so every stage, the scene
validator included, reads it without importing the simulator; the classes it names are imported
only when asked for (:meth:`EnvSettings.sim_class`, :meth:`EnvSettings.scripted_class`), as gym's
registry names its entry points.

Discovery settings (:class:`DiscoverySettings`) follow the paper's table ``tab:causal_discovery_params``
(appendix "Causal Discovery Setup and Results").
The paper's values for every env: ``alpha_level`` 0.005, ``pc_alpha`` 0.1, ``tau_min = tau_max = 1``,
``max_cond_parent_count`` 3 (its motivation study spells the limit out as "Py: 3, Px: 0", i.e.
``max_conds_py = 3``, ``max_conds_px = 0``), missing value -99, episodes kept apart (the paper's
"missing padding length 5"; ``pcmciplus`` pools episodes as separate datasets, the exact form of
that intent). The CI test is robust_parcorr except in two_door, where the paper runs G² on
MiniGrid's discrete state; our two_door is continuous, so its setting names the CI test chosen
by measurement (docs/measurements.md, "Causal discovery") and ``discretize`` says whether it runs on
the discretized view.

How determinism is handled (measured, docs/measurements.md, "Causal discovery"): with ``max_conds_px = 0`` the MCI
condition set of X -> Y is Y's strongest lagged parents only, so a deterministic update
(semi-implicit Euler: x' = x + dt (v (1 - drag) + k u)) never makes Y an exact function of the
conditions, and the "exact linear function -> p = 1" rule of ``ci_tests`` does not fire on true
links.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass, field
from typing import Any

__all__ = ["MISSING", "DiscoverySettings", "MappoConfig", "SceneRules", "EnvSettings", "SETTINGS", "settings_for",
           "check_args", "env_names"]

MISSING = -99.0  # the paper's missing value (tigramite missing_flag) for masked variables


@dataclass(frozen=True)
class DiscoverySettings:
    """How causal discovery runs on an env's discovery view.

    Attributes:
        ci_test: ``robust_parcorr``, ``parcorr`` or ``gsquared``.
        tau_min, tau_max: lags searched (the paper: 1, 1; only lagged links, no contemporaneous
            phase).
        pc_alpha: significance level of every CI test.
        alpha_level: threshold of the binary mask and of the soft mask's ψ = log(α / (p + ε)).
        max_conds_py: lagged parents of Y used as MCI conditions (paper: 3).
        max_conds_px: lagged parents of X used as MCI conditions (paper: 0).
        max_conds_dim: PC1's / PC's largest condition set (the paper's max_cond_parent_count).
        heading: how a heading enters the discovery view: ``angle`` (the yaw, computed from
            cos/sin and unwrapped) or ``components`` (the cos/sin columns);
            :func:`icwm_mj.discovery.view.discovery_view`.
        thrust: the physical view (default): an agent with a heading and a ``forward`` action
            (two_door) also enters as its world-frame thrust ``agent{i}.fx/fy = forward · (cos,
            sin)(yaw)``, derived action columns whose rows fold back into forward and the heading
            (the simulator's force is that product, which a partial correlation cannot see on
            forward and yaw alone); False: the raw view. No effect in an env without a heading.
        noise, noise_seed: observation noise added before discovery to every continuous view
            state column (position, velocity, heading, controller), N(0, (noise · sd)²) with the
            column's sd, drawn from ``noise_seed``: the simulators are deterministic, and exactly
            linear mechanisms (a yaw rate, an integrating position) break the CI tests otherwise
            (``icwm_mj.discovery.study.discover_episodes``). 0 adds none.
        own_past: PCMCI+'s PC1 conditions every test X -> Y_t on Y_{t-1} too (our extension,
            :func:`icwm_mj.discovery.pcmci.pcmciplus`; False is tigramite's PC1).
        px_own_past_when_determined: where X's lagged parents determine X (1 − R² at most this),
            PCMCI+'s MCI conditions keep only X's own past (our extension,
            :func:`icwm_mj.discovery.pcmci.pcmciplus`; None is tigramite's MCI). Matters only with
            ``max_conds_px`` > 0 or None.
        missing_flag: the value marking masked entries.
        discretize: run on the discretized view (cells, heading quadrant, door states, action
            signs; G² needs discrete data).
        threshold_actions: action components that act through a threshold (``interact > 0``):
            the ground truth intervenes on them by switching them across it.
        kappa, eps: the soft mask Γ = σ(log(α / (p + ε)) / κ) (paper: κ = 1).
        cell: grid cell size (m) of the discretized view's position levels.
        truth_resolution: the ground truth counts an edge in a state when a one-sd change of the
            input (or the switch of a discrete one) moves the output by at least this many sd of
            the output's one-step change; the paper's tolerance ε in std-div that sizes the
            datasets (0.1; 0.5 for two_door).
    """

    ci_test: str = "robust_parcorr"
    tau_min: int = 1
    tau_max: int = 1
    pc_alpha: float = 0.1
    alpha_level: float = 0.005
    max_conds_py: int | None = 3
    max_conds_px: int | None = 0
    max_conds_dim: int | None = 3
    own_past: bool = False
    px_own_past_when_determined: float | None = None
    heading: str = "angle"
    thrust: bool = True
    noise: float = 0.0
    noise_seed: int = 0
    missing_flag: float = MISSING
    discretize: bool = False
    threshold_actions: tuple[str, ...] = ()
    kappa: float = 1.0
    eps: float = 1e-12
    truth_resolution: float = 0.1
    cell: float = 0.3

    def __post_init__(self) -> None:
        if self.ci_test not in ("robust_parcorr", "parcorr", "gsquared"):
            raise ValueError(f"DiscoverySettings.ci_test: unknown test {self.ci_test!r}")
        if not 0 <= self.tau_min <= self.tau_max or self.tau_max < 1:
            raise ValueError(f"DiscoverySettings.tau_min/tau_max: need 0 <= tau_min <= tau_max, tau_max >= 1, "
                             f"got {self.tau_min}, {self.tau_max}")
        for name in ("pc_alpha", "alpha_level"):
            v = getattr(self, name)
            if not 0.0 < v <= 1.0:
                raise ValueError(f"DiscoverySettings.{name}: must lie in (0, 1], got {v}")
        if not (isinstance(self.noise, (int, float)) and 0.0 <= self.noise < 1.0):
            raise ValueError(f"DiscoverySettings.noise: must lie in [0, 1), got {self.noise!r}")
        if self.heading not in ("angle", "components"):
            raise ValueError(f"DiscoverySettings.heading: expected 'angle' or 'components', got {self.heading!r}")
        if not isinstance(self.thrust, bool):
            raise ValueError(f"DiscoverySettings.thrust: expected true or false, got {self.thrust!r}")
        if self.ci_test == "gsquared" and not self.discretize:
            raise ValueError("DiscoverySettings.ci_test: gsquared needs discretize=True (continuous state)")


@dataclass(frozen=True)
class MappoConfig:
    """Networks and PPO constants of MAPPO (:mod:`icwm_mj.experts.mappo`; each env's preset is
    :attr:`EnvSettings.mappo`). Paper-table fields first; rollout/optimisation sizes (not in the
    table) after."""

    actor_cells: int = 64
    actor_depth: int = 2
    critic_cells: int = 64
    critic_depth: int = 2
    lr: float = 5e-4
    max_grad_norm: float = 1.0
    value_coeff: float = 0.5
    clip_epsilon: float = 0.2
    gamma: float = 0.99
    lmbda: float = 0.9
    entropy_coeff: float = 0.01
    worlds: int = 64              # batched worlds per rollout
    rollout_steps: int = 100      # steps per world per iteration (frames_per_batch = worlds x steps)
    epochs: int = 8
    minibatch: int = 800
    eval_every: int = 10          # iterations between deterministic evaluations (checkpoint selection)
    eval_episodes: int = 32
    shaping: str = "default"      # training reward shaping (experts.train.SHAPING; default: EnvSettings.shaping)
    bc_rounds: int = 0            # behaviour-cloning warm start from the scripted expert (DAgger rounds; 0: none)
    bc_steps: int = 500           # steps per world per BC round
    bc_epochs: int = 20           # passes over the aggregated BC data after each round
    critic_warmup: int = 0        # PPO iterations that train only the critic (after a BC warm start)
    normalize_advantage: bool = False   # per-minibatch advantage standardisation (as the MAPPO reference code)


@dataclass(frozen=True)
class SceneRules:
    """What a layout of the env may hold (:func:`icwm_mj.scenes.layout.validate` enforces it).

    Attributes:
        agent_range: (lo, hi) agent counts the scene and the simulator take
            (:attr:`EnvSettings.agent_counts` are the ones with experts and paper settings).
        door_colors: the doors the env needs, exactly one of each colour (empty: the env has no doors).
        goals: ``none`` (the task has no goals; goals and goal_region are refused), ``fixed`` (one
            fixed goal per agent) or ``any`` (fixed goals or a goal_region to draw them from).
        transitions: the transition rules the env implements.
        task: what the task is, for messages (``"opening the doors in order"``).
    """

    agent_range: tuple[int, int] = (2, 2)
    door_colors: tuple[str, ...] = ()
    goals: str = "any"
    transitions: tuple[str, ...] = ("bounded",)
    task: str = "reaching the goals"

    def __post_init__(self) -> None:
        if self.goals not in ("none", "fixed", "any"):
            raise ValueError(f"SceneRules.goals: must be 'none', 'fixed' or 'any', got {self.goals!r}")
        lo, hi = self.agent_range
        if not 1 <= lo <= hi:
            raise ValueError(f"SceneRules.agent_range: need 1 <= lo <= hi, got {self.agent_range}")


Cardinality = dict[tuple[int, "str | None"], int]
"""(n_agents, obs) -> training transitions; obs ``None`` matches every observation mode."""


@dataclass(frozen=True)
class EnvSettings:
    """Everything an env brings that later stages read as data.

    Attributes:
        env: env name.
        sim: import path ``module:Class`` of the env's :class:`~icwm_mj.envs.core.Sim` subclass
            (its physics, observations, reward and task success, :meth:`Sim.success`).
        scripted: import path of the env's scripted expert.
        obs_modes: observation modes (the first is the default, ``full``).
        agent_counts: agent counts with experts and paper settings (the first is the default).
        scene: what a layout of the env may hold.
        mappo: the MAPPO preset (the paper's table).
        binary_actions: action dimensions the MAPPO policy emits as a Bernoulli in {-1, +1}.
        bar: the quality bar of a trained expert (held-out success rate).
        shaping: the training reward shaping MAPPO uses by default (``none``, ``bay``, ``doors``:
            :data:`icwm_mj.experts.train.SHAPING`).
        cardinality: the paper's training-set sizes (Appendix "Dataset Cardinality", starred entries).
        cardinality_high: the ``paper-high`` sizes (double-starred entries; empty: none).
        probe_per_cell: grid-probe transitions per cell (the paper's error-density density).
        probe_resolution: grid-probe cell size (m); None: the layout's width over 13 (the paper's
            13 x 6 grid of two_door).
        discovery: causal-discovery settings.
    """

    env: str
    sim: str
    scripted: str
    obs_modes: tuple[str, ...]
    agent_counts: tuple[int, ...]
    scene: SceneRules
    mappo: MappoConfig = field(default_factory=MappoConfig)
    binary_actions: tuple[int, ...] = ()
    bar: float = 0.9
    shaping: str = "none"
    cardinality: Cardinality = field(default_factory=dict)
    cardinality_high: Cardinality = field(default_factory=dict)
    probe_per_cell: int = 100
    probe_resolution: float | None = None
    discovery: DiscoverySettings = field(default_factory=DiscoverySettings)

    def __post_init__(self) -> None:
        lo, hi = self.scene.agent_range
        if not self.agent_counts or any(not lo <= n <= hi for n in self.agent_counts):
            raise ValueError(f"EnvSettings.agent_counts: {self.agent_counts} outside the scene's "
                             f"{self.scene.agent_range}")
        if not self.obs_modes or self.obs_modes[0] != "full":
            raise ValueError(f"EnvSettings.obs_modes: need 'full' first, got {self.obs_modes}")

    @property
    def default_agents(self) -> int:
        return self.agent_counts[0]

    def sim_class(self) -> type:
        """The env's ``Sim`` subclass (imported on first use)."""
        return _load(self.sim)

    def scripted_class(self) -> type:
        """The env's scripted expert class (imported on first use)."""
        return _load(self.scripted)


def _load(path: str) -> Any:
    module, _, name = path.partition(":")
    return getattr(importlib.import_module(module), name)


SETTINGS: dict[str, EnvSettings] = {s.env: s for s in (
    EnvSettings(
        "navigation", sim="icwm_mj.envs.navigation:Navigation", scripted="icwm_mj.experts.scripted:NavigationScripted",
        obs_modes=("full", "partial"), agent_counts=(2, 3, 4), scene=SceneRules(agent_range=(2, 16)),
        mappo=MappoConfig(), bar=0.95, shaping="none",
        cardinality={(2, "full"): 315_700, (2, "partial"): 285_285, (3, None): 35_376, (4, None): 74_496},
        probe_resolution=0.1,
        # measured (docs/measurements.md, "Causal discovery", paper-size data, 5 seeds, PCMCI+ SHD at σ = 0.99 / 0.01):
        # parcorr on 1%-sd observation noise 4.8 / 14.4 (robust_parcorr 4.4 / 37.4); own_past on
        # (off: 5.8 / 23.2)
        discovery=DiscoverySettings(ci_test="parcorr", noise=0.01, own_past=True)),
    EnvSettings(
        "give_way", sim="icwm_mj.envs.give_way:GiveWay", scripted="icwm_mj.experts.scripted:GiveWayScripted",
        obs_modes=("full", "noisy"), agent_counts=(2,), scene=SceneRules(goals="fixed"),
        mappo=MappoConfig(actor_cells=16, critic_cells=16), bar=0.90, shaping="bay",
        cardinality={(2, None): 30_030}, cardinality_high={(2, None): 119_886}, probe_resolution=0.04,
        # measured (docs/measurements.md, "Causal discovery", as above): parcorr on 1%-sd observation noise 2.6 / 36.4
        # (robust_parcorr 3.2 / 51.4); own_past finds ux -> x, which tigramite's PC1 drops in its
        # unconditional test (off: 3.6 / 46.0, AUROC 0.955 instead of 0.987)
        discovery=DiscoverySettings(ci_test="parcorr", noise=0.01, own_past=True)),
    EnvSettings(
        "two_door", sim="icwm_mj.envs.two_door:TwoDoor", scripted="icwm_mj.experts.scripted:TwoDoorScripted",
        obs_modes=("full", "partial"), agent_counts=(2,),
        scene=SceneRules(door_colors=("red", "blue"), goals="none", transitions=("bounded", "wrap"),
                         task="opening the doors in order"),
        mappo=MappoConfig(actor_depth=3, critic_depth=3, max_grad_norm=0.5, gamma=0.9, lmbda=0.8,
                          entropy_coeff=0.001),
        binary_actions=(2,), bar=0.90, shaping="doors",
        cardinality={(2, None): 84_000}, cardinality_high={(2, None): 2_021_250}, probe_per_cell=200,
        # measured (docs/measurements.md, "Causal discovery", as above, against ground truth version 4): parcorr on
        # 1%-sd observation noise 9.4 / 51.6 (robust_parcorr 14.4 / 112.4); the heading as its
        # angle (cos/sin: 17.2 / 108.8); max_conds_px unlimited (px 0: 17.2 / 93.2, px 1: 8.6 /
        # 76.6); own_past off (on: 14.2 / 48.2). G² on the discretized view (seed 0, σ = 0.99):
        # AUROC 0.907 vs 0.896 but SHD 37 vs 11, and PC with G² takes minutes
        # px_own_past_when_determined stays off: 1e-3 finds vyaw -> yaw at σ = 0.99 (SHD definite
        # 2.4 instead of 3.6) but adds 3.6-11.6 definite errors at σ <= 0.75 (docs/measurements.md)
        discovery=DiscoverySettings(ci_test="parcorr", noise=0.01, threshold_actions=("interact",),
                                    truth_resolution=0.5, max_conds_px=None)),
)}


def env_names() -> tuple[str, ...]:
    """The registered envs, in registration order."""
    return tuple(SETTINGS)


def settings_for(env: str) -> EnvSettings:
    """The settings record of ``env`` (a KeyError names the known envs)."""
    try:
        return SETTINGS[env]
    except KeyError:
        raise KeyError(f"env {env!r}: no settings (known: {', '.join(sorted(SETTINGS))})") from None


def check_args(env: str, obs: str | None = None, n_agents: int | None = None, *,
               any_count: bool = False) -> EnvSettings:
    """The one check of an (env, obs, n_agents) request; returns the env's record.

    A ValueError names the first bad field: ``env`` unknown, ``obs`` not one of the env's modes,
    ``n_agents`` not one of :attr:`EnvSettings.agent_counts` (or, with ``any_count``, outside the
    scene's :attr:`SceneRules.agent_range`: what the simulator itself takes). ``None`` skips a field.
    """
    s = SETTINGS.get(env) if isinstance(env, str) else None
    if s is None:
        raise ValueError(f"env {env!r}: unknown (known: {', '.join(sorted(SETTINGS))})")
    if obs is not None and obs not in s.obs_modes:
        raise ValueError(f"obs {obs!r}: env {env!r} supports {s.obs_modes}")
    if n_agents is not None:
        if any_count:
            lo, hi = s.scene.agent_range
            if isinstance(n_agents, bool) or not isinstance(n_agents, int) or not lo <= n_agents <= hi:
                raise ValueError(f"n_agents={n_agents!r}: env {env!r} supports {lo} to {hi} agents")
        elif n_agents not in s.agent_counts:
            raise ValueError(f"n_agents={n_agents}: env {env!r} supports {s.agent_counts}")
    return s
